"""The episode store: a zarr v3 directory in the replay-buffer style, one group per episode.

Layout (``DIR`` is the dataset)::

    DIR/zarr.json                   root group; attributes = dataset metadata (task, sensor, env
                                    config, seeds rule, feature schema, package versions, expert)
    DIR/episodes/<attempt:06d>/     one zarr group per finished attempt, attributes = the
                                    episode record (seed, length, success, checksums, stats)
        data/<key>                  (T, ...) per-frame arrays: every observation key, ``action``,
                                    ``reward``, ``success``; images chunked per frame inside one
                                    shard (one file per key per episode), Blosc-zstd
    DIR/meta/                       index written when a collection finishes: ``episode_ends``,
                                    ``attempts``, ``seeds``, ``success`` arrays; attrs: summary,
                                    normalisation statistics
    DIR/cache/                      downsampled copies for training (derived, safe to delete)
    DIR/.tmp/                       episodes being written (ignored by readers)
    DIR/.lock                       held by the collecting process

Crash safety: an episode is written into ``DIR/.tmp`` and renamed into ``episodes/`` in one
``os.rename``, so an episode directory either is complete or does not exist. The list of
episodes is always derived from what is on disk; ``meta/`` is a derived snapshot that tells
readers the collection finished.

An attempt whose episode failed and was not kept leaves a group with attributes only
(``stored: false``) so that a resumed collection does not run it again.

Why one module of about 560 lines: it is one idea, the on-disk format. The writer (the
crash-safe commit), the reader (checksummed reads, the damage report) and the index share the
layout above and its crash-safety rules; split, one file format would be spread over several
modules that must change together.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import uuid
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tacbench._deps import require
from tacbench._io import atomic_write_text
from tacbench.data import stats as _stats

FORMAT = "tacbench.episodes"
FORMAT_VERSION = 1
# Per-frame arrays every episode has besides the observation keys.
RESERVED_KEYS = ("action", "reward", "success")
# Metadata fields that must match for two collections to share a directory.
IDENTITY_FIELDS = ("task", "sensor", "env_config", "base_seed", "stop_on_success", "expert", "features",
                   "tacbench_version", "action_noise")
_RECORD_FIELDS = ("attempt", "seed", "length", "success", "success_ever", "stored")
# Arrays whose frames are bigger than this are chunked per frame (random frame access);
# smaller ones are one chunk per episode.
_FRAME_CHUNK_BYTES = 16 * 1024


class StoreError(ValueError):
    """A directory that is not a valid episode store, or one that conflicts with a request."""


def _zarr():
    return require("zarr", "the episode store (zarr v3)")


def jsonable(obj: Any) -> Any:
    """Tuples -> lists, numpy scalars/arrays -> Python, recursively (for attrs and identity)."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _without_defaults(value: Any, default: Any) -> Any:
    """``value`` with every (nested) dict entry equal to its ``default`` removed."""
    if not (isinstance(value, dict) and isinstance(default, dict)):
        return value
    out = {}
    for k, v in value.items():
        if k in default:
            v = _without_defaults(v, default[k])
            if v == default[k] or v == {}:  # at its default, or nested and all at defaults
                continue
        out[k] = v
    return out


def features_from_space(observation_space, action_space) -> dict[str, dict[str, Any]]:
    """The store's per-frame schema {key: {"shape", "dtype", "source"}} from gymnasium spaces."""
    feats: dict[str, dict[str, Any]] = {}
    for key, space in observation_space.spaces.items():
        if key in RESERVED_KEYS:
            raise StoreError(f"observation key {key!r} collides with a reserved store key {RESERVED_KEYS}")
        feats[key] = {"shape": list(space.shape), "dtype": np.dtype(space.dtype).name, "source": "observation"}
    feats["action"] = {"shape": list(action_space.shape), "dtype": np.dtype(action_space.dtype).name,
                       "source": "action"}
    feats["reward"] = {"shape": [], "dtype": "float32", "source": "reward"}
    feats["success"] = {"shape": [], "dtype": "bool", "source": "success"}
    return feats


def checksum(arr: np.ndarray) -> str:
    """Content hash of an array (shape, dtype and bytes)."""
    arr = np.ascontiguousarray(arr)
    h = hashlib.blake2b(digest_size=16)
    h.update(f"{arr.dtype.str}{arr.shape}".encode())
    h.update(memoryview(arr).cast("B"))
    return h.hexdigest()


@dataclass(frozen=True)
class EpisodeRecord:
    """One finished attempt as found on disk.

    Attributes:
        attempt: attempt index within the collection (its seed is ``derive_seed(base, attempt)``).
        seed: the episode seed given to ``env.reset``.
        length: number of stored frames T (0 when not stored).
        success: the task's held success at the last step.
        success_ever: success held at any step.
        stored: whether the frames are stored (false for a failure that was not kept).
        path: the episode's group directory.
        attrs: every attribute of the episode group (return, checksums, stats, timing...).
    """

    attempt: int
    seed: int
    length: int
    success: bool
    success_ever: bool
    stored: bool
    path: Path
    attrs: Mapping[str, Any]


def _read_json(path: Path, what: str) -> dict[str, Any]:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise StoreError(f"{what}: missing {path}") from None
    except (OSError, ValueError) as err:
        raise StoreError(f"{what}: unreadable {path} ({err})") from None


def _compressor(dtype: np.dtype):
    from zarr.codecs import BloscCodec

    shuffle = "bitshuffle" if dtype.itemsize == 1 else "shuffle"
    return BloscCodec(cname="zstd", clevel=3, shuffle=shuffle)


def write_episode_group(path: Path, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> None:
    """Write one episode group at ``path`` (a fresh directory). Not atomic by itself: callers
    write into the store's temporary area and rename (see :meth:`EpisodeStore.commit`)."""
    zarr = _zarr()
    group = zarr.open_group(str(path), mode="w-", zarr_format=3)
    data = group.create_group("data")
    for key, arr in arrays.items():
        arr = np.ascontiguousarray(arr)
        frame_bytes = int(np.prod(arr.shape[1:], dtype=np.int64)) * arr.dtype.itemsize
        t = max(1, arr.shape[0])
        if frame_bytes > _FRAME_CHUNK_BYTES:
            chunks, shards = (1, *arr.shape[1:]), (t, *arr.shape[1:])
        else:
            chunks, shards = (t, *arr.shape[1:]), None
        z = data.create_array(key, shape=arr.shape, chunks=chunks, shards=shards, dtype=arr.dtype,
                              compressors=_compressor(arr.dtype), fill_value=0,
                              config={"write_empty_chunks": True})
        if arr.shape[0]:
            z[...] = arr
    # Attributes last: a group with its attributes is what readers look for.
    group.attrs.update(jsonable(dict(attrs)))


class EpisodeStore:
    """An episode store on disk. Open with :meth:`open` (read) or :meth:`create_or_open`
    (collection). Episodes are ordered by attempt index."""

    def __init__(self, root: Path, meta: Mapping[str, Any]):
        self.root = Path(root)
        self.meta = dict(meta)

    # --- opening ------------------------------------------------------------------------------
    @classmethod
    def open(cls, path: str | os.PathLike) -> EpisodeStore:
        """Open an existing store; raises :class:`StoreError` naming what is wrong."""
        root = Path(path)
        if not root.exists():
            raise StoreError(f"{root} is not a dataset directory (it does not exist)")
        if not root.is_dir():
            raise StoreError(f"{root} is not a dataset directory (it is a file)")
        if not (root / "zarr.json").exists():
            raise StoreError(f"{root} is not a Tac-Bench episode store (no zarr.json at its root)")
        node = _read_json(root / "zarr.json", f"dataset {root}")
        meta = node.get("attributes", {})
        if node.get("zarr_format") != 3 or meta.get("format") != FORMAT:
            raise StoreError(f"{root} is a zarr store but not a Tac-Bench episode store "
                             f"(format={meta.get('format')!r})")
        if int(meta.get("format_version", 0)) > FORMAT_VERSION:
            raise StoreError(
                f"{root} was written by a newer tacbench (store format {meta.get('format_version')}, this "
                f"version reads up to {FORMAT_VERSION}); upgrade tacbench"
            )
        missing = [k for k in ("task", "sensor", "features", "fps", "base_seed") if k not in meta]
        if missing:
            raise StoreError(f"{root}/zarr.json lacks dataset metadata fields {missing}")
        store = cls(root, meta)
        store.attempts()  # validates every episode group
        return store

    @classmethod
    def create_or_open(cls, path: str | os.PathLike, meta: Mapping[str, Any],
                       defaults: Mapping[str, Any] | None = None) -> EpisodeStore:
        """Create a store with ``meta`` or open the existing one, refusing to mix datasets:
        an existing store must agree with ``meta`` on every field of ``IDENTITY_FIELDS``.

        ``defaults``: {identity field: its value's defaults} (e.g. the env config's field
        defaults): entries equal to their default are left out of the comparison on both
        sides, so a store written before a field existed still matches a collection that
        leaves the new field at its default (the behaviour the old code had)."""
        root = Path(path)
        meta = jsonable(dict(meta))
        meta.setdefault("format", FORMAT)
        meta.setdefault("format_version", FORMAT_VERSION)
        defaults = jsonable(dict(defaults or {}))
        if (root / "zarr.json").exists():
            store = cls.open(root)

            def same(k: str) -> bool:
                a, b = store.meta.get(k), meta.get(k)
                if k in defaults:
                    a, b = _without_defaults(a, defaults[k]), _without_defaults(b, defaults[k])
                return a == b

            diffs = [k for k in IDENTITY_FIELDS if not same(k)]
            if diffs:
                lines = [f"  {k}: stored {_short(store.meta.get(k))}, requested {_short(meta.get(k))}" for k in diffs]
                raise StoreError(
                    f"{root} holds a dataset of task {store.meta.get('task')!r} with sensor "
                    f"{store.meta.get('sensor')!r} that differs from this collection in:\n" + "\n".join(lines)
                    + "\nrefusing to mix datasets: choose another --out directory"
                )
            store._ensure_group_nodes()
            return store
        if root.is_symlink() and not root.exists():  # e.g. a relative link copied elsewhere
            raise StoreError(f"{root} is a symbolic link to {os.readlink(root)}, which does not exist")
        if root.exists() and any(root.iterdir()):
            raise StoreError(f"{root} exists, is not empty and is not a Tac-Bench episode store; "
                             "refusing to write into it")
        root.mkdir(parents=True, exist_ok=True)
        node = {"zarr_format": 3, "node_type": "group", "attributes": meta}
        atomic_write_text(root / "zarr.json", json.dumps(node, indent=2))
        store = cls(root, meta)
        store._ensure_group_nodes()
        return store

    def _ensure_group_nodes(self) -> None:
        """``episodes/`` is a zarr group too, so the whole store opens as one valid zarr
        hierarchy (stores written before this have it added when reopened for writing)."""
        (self.root / "episodes").mkdir(exist_ok=True)
        node = self.root / "episodes" / "zarr.json"
        if not node.exists():
            atomic_write_text(node, json.dumps({"zarr_format": 3, "node_type": "group", "attributes": {}}, indent=2))

    # --- metadata -----------------------------------------------------------------------------
    @property
    def task(self) -> str:
        return self.meta["task"]

    @property
    def sensor(self) -> str:
        return self.meta["sensor"]

    @property
    def fps(self) -> float:
        return float(self.meta["fps"])

    @property
    def features(self) -> dict[str, dict[str, Any]]:
        """{key: {"shape": [...], "dtype": str, "source": "observation"|"action"|...}}"""
        return self.meta["features"]

    @property
    def observation_keys(self) -> list[str]:
        return [k for k, f in self.features.items() if f["source"] == "observation"]

    # --- episodes -----------------------------------------------------------------------------
    def attempts(self) -> list[EpisodeRecord]:
        """Every finished attempt on disk (stored or not), by attempt index; validated."""
        ep_dir = self.root / "episodes"
        if not ep_dir.is_dir():
            raise StoreError(f"{self.root} lacks its episodes/ directory (partial or damaged store)")
        records = []
        for entry in sorted(ep_dir.iterdir()):
            if entry.name.startswith(".") or entry.name == "zarr.json":
                continue
            records.append(self._record(entry))
        return records

    def episodes(self, success_only: bool = False) -> list[EpisodeRecord]:
        """Stored episodes (with frames), by attempt index; optionally only successful ones."""
        return [r for r in self.attempts() if r.stored and (r.success or not success_only)]

    def _record(self, entry: Path) -> EpisodeRecord:
        where = f"episode {entry.name} of {self.root}"
        if not entry.name.isdigit():
            raise StoreError(f"{where}: unexpected entry in episodes/ (names are attempt numbers)")
        node = _read_json(entry / "zarr.json", where)
        attrs = node.get("attributes", {})
        missing = [f for f in _RECORD_FIELDS if f not in attrs]
        if missing:
            raise StoreError(f"{where}: episode attributes lack {missing} (incomplete write?)")
        if int(attrs["attempt"]) != int(entry.name):
            raise StoreError(f"{where}: directory name and attempt attribute ({attrs['attempt']}) disagree")
        if attrs["stored"]:
            length = int(attrs["length"])
            for key, feat in self.features.items():
                arr_dir = entry / "data" / key
                anode = _read_json(arr_dir / "zarr.json", f"{where}, key {key!r}")
                shape = [length, *feat["shape"]]
                if anode.get("shape") != shape or anode.get("data_type") != feat["dtype"]:
                    raise StoreError(
                        f"{where}, key {key!r}: array is {anode.get('shape')} {anode.get('data_type')}, "
                        f"expected {shape} {feat['dtype']}"
                    )
                # zarr reads a missing chunk as zeros; insist that the data files exist.
                if length and not (arr_dir / "c").is_dir():
                    raise StoreError(f"{where}, key {key!r}: the data files are missing ({arr_dir}/c)")
        return EpisodeRecord(
            attempt=int(attrs["attempt"]), seed=int(attrs["seed"]), length=int(attrs["length"]),
            success=bool(attrs["success"]), success_ever=bool(attrs["success_ever"]),
            stored=bool(attrs["stored"]), path=entry, attrs=attrs,
        )

    def arrays(self, rec: EpisodeRecord) -> dict[str, Any]:
        """Lazy zarr arrays of one stored episode, {key: zarr.Array}."""
        if not rec.stored:
            raise StoreError(f"attempt {rec.attempt} of {self.root} has no stored frames (failure not kept)")
        zarr = _zarr()
        group = zarr.open_group(str(rec.path / "data"), mode="r", zarr_format=3)
        return {key: group[key] for key in self.features}

    def read_episode(self, rec: EpisodeRecord, keys: Sequence[str] | None = None,
                     verify: bool = True) -> dict[str, np.ndarray]:
        """All frames of one stored episode as numpy arrays, checked against the checksums
        recorded when it was written (a mismatch raises :class:`StoreError`). ``verify=False``
        skips the check, a blake2b pass over the bytes read: 1.11-1.15x the read time of a
        100-episode FlexiTac store (benchmarks/RESULTS.md, "Data layer")."""
        arrs = self.arrays(rec)
        out = {}
        for key in keys or list(self.features):
            try:
                out[key] = np.asarray(arrs[key][...])
            except Exception as err:  # codec / IO errors from a damaged shard
                raise StoreError(f"episode {rec.path.name} of {self.root}, key {key!r}: cannot read its data "
                                 f"({type(err).__name__}: {err}) (corrupt)") from err
            if verify:
                expect = rec.attrs.get("checksums", {}).get(key)
                if expect is not None and checksum(out[key]) != expect:
                    raise StoreError(f"episode {rec.path.name} of {self.root}, key {key!r}: data does not "
                                     "match its checksum (corrupt)")
        return out

    def verify(self) -> int:
        """Read every stored episode and check its checksums; returns the number checked.
        Raises :class:`StoreError` naming every damaged episode (see :meth:`damaged`)."""
        bad = self.damaged()
        if bad:
            raise StoreError(damage_report(self.root, bad))
        return len(self.episodes())

    def damaged(self) -> dict[int, str]:
        """{attempt: what is wrong} for every stored episode whose data cannot be read or does
        not match its checksums (empty for a healthy store)."""
        bad = {}
        for rec in self.episodes():
            try:
                self.read_episode(rec)
            except StoreError as err:
                bad[rec.attempt] = str(err)
        return bad

    # --- writing ------------------------------------------------------------------------------
    @property
    def tmp_dir(self) -> Path:
        return self.root / ".tmp"

    def episode_path(self, attempt: int) -> Path:
        return self.root / "episodes" / f"{attempt:06d}"

    def commit(self, attempt: int, arrays: Mapping[str, np.ndarray] | None, attrs: Mapping[str, Any]) -> bool:
        """Write an attempt into the temporary area and rename it into place. ``arrays`` None
        records a finished attempt without frames. Returns False if the attempt was already on
        disk (the new copy is discarded: the same seed gives the same episode)."""
        return commit_episode(self.root, attempt, arrays, attrs, features=self.features)

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Exclusive writer lock for the duration of a collection (released if the process dies).
        The lock is held on the root ``zarr.json``, written once at creation and never replaced,
        so the store needs no lock file outside its zarr hierarchy."""
        fd = os.open(self.root / "zarr.json", os.O_RDONLY)
        try:
            try:
                import fcntl

                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except ImportError:  # not POSIX: no lock
                pass
            except OSError:
                raise RuntimeError(f"another collection is writing into {self.root} (its .lock is held)") from None
            yield
        finally:
            os.close(fd)

    def clean_tmp(self, keep_dir: bool = True) -> None:
        """Remove leftovers of interrupted writes (call while holding :meth:`lock`)."""
        if self.tmp_dir.exists():
            shutil.rmtree(self.tmp_dir, ignore_errors=True)
        if keep_dir:
            self.tmp_dir.mkdir(exist_ok=True)

    def remove_attempts(self, attempts: Sequence[int]) -> None:
        """Delete attempts (rename out of ``episodes/`` first, so the removal is atomic)."""
        self.tmp_dir.mkdir(exist_ok=True)
        for a in attempts:
            src = self.episode_path(a)
            if src.exists():
                dst = self.tmp_dir / f"trash-{a:06d}-{uuid.uuid4().hex[:8]}"
                os.rename(src, dst)
                shutil.rmtree(dst, ignore_errors=True)
        self.invalidate_index()

    # --- the index (meta/) ------------------------------------------------------------------------
    def invalidate_index(self) -> None:
        meta = self.root / "meta"
        if meta.exists():
            self.tmp_dir.mkdir(exist_ok=True)
            dst = self.tmp_dir / f"old-meta-{uuid.uuid4().hex[:8]}"
            os.rename(meta, dst)
            shutil.rmtree(dst, ignore_errors=True)

    def write_index(self, summary: Mapping[str, Any]) -> None:
        """Write ``meta/`` (episode_ends, attempts, seeds, success; stats in its attributes)
        for the stored episodes, marking the collection finished."""
        zarr = _zarr()
        recs = self.episodes()
        lengths = np.array([r.length for r in recs], dtype=np.int64)
        attrs = {
            **jsonable(dict(summary)),
            "complete": True,
            "fingerprint": self.fingerprint(),
            "stats": _stats.aggregate([r.attrs["stats"] for r in recs]) if recs else {},
            "stats_success_only": _stats.aggregate([r.attrs["stats"] for r in recs if r.success])
            if any(r.success for r in recs) else {},
        }
        self.tmp_dir.mkdir(exist_ok=True)
        tmp = self.tmp_dir / f"meta-{uuid.uuid4().hex[:8]}"
        group = zarr.open_group(str(tmp), mode="w-", zarr_format=3)
        for name, values in (("episode_ends", np.cumsum(lengths)), ("attempts", [r.attempt for r in recs]),
                             ("seeds", [r.seed for r in recs]), ("success", [r.success for r in recs])):
            values = np.asarray(values, dtype=bool if name == "success" else np.int64)
            z = group.create_array(name, shape=values.shape, chunks=(max(1, len(values)),), dtype=values.dtype,
                                   fill_value=0)
            if len(values):
                z[...] = values
        group.attrs.update(attrs)
        self.invalidate_index()
        os.rename(tmp, self.root / "meta")

    def index(self) -> dict[str, Any] | None:
        """The ``meta/`` snapshot's attributes if it matches the episodes on disk, else None
        (a collection that was interrupted or is still running)."""
        path = self.root / "meta" / "zarr.json"
        if not path.exists():
            return None
        attrs = _read_json(path, f"index of {self.root}").get("attributes", {})
        if attrs.get("fingerprint") != self.fingerprint():
            return None
        return attrs

    @property
    def complete(self) -> bool:
        """Whether a collection finished writing this store (``meta/`` matches the episodes)."""
        return self.index() is not None

    def fingerprint(self, records: Sequence[EpisodeRecord] | None = None) -> str:
        """Hash of the attempts, seeds, outcomes and data checksums on disk."""
        h = hashlib.blake2b(digest_size=16)
        for r in self.attempts() if records is None else records:
            h.update(json.dumps([r.attempt, r.seed, r.length, r.success, r.stored,
                                 sorted(r.attrs.get("checksums", {}).items())]).encode())
        return h.hexdigest()

    def stats(self, records: Sequence[EpisodeRecord] | None = None) -> dict[str, dict[str, list]]:
        """Per-key normalisation statistics (min, max, mean, std, count) over ``records``
        (default: all stored episodes), aggregated from the per-episode statistics."""
        recs = self.episodes() if records is None else records
        return _stats.aggregate([r.attrs["stats"] for r in recs])


def commit_episode(root: Path, attempt: int, arrays: Mapping[str, np.ndarray] | None, attrs: Mapping[str, Any],
                   features: Mapping[str, Any]) -> bool:
    """See :meth:`EpisodeStore.commit`; a plain function so that worker processes can call it
    without opening the store."""
    root = Path(root)
    final = root / "episodes" / f"{attempt:06d}"
    if final.exists():
        return False
    tmp_root = root / ".tmp"
    tmp_root.mkdir(exist_ok=True)
    tmp = tmp_root / f"ep-{attempt:06d}-{uuid.uuid4().hex[:8]}"
    attrs = dict(attrs)
    if arrays is not None:
        missing = set(features) - set(arrays)
        extra = set(arrays) - set(features)
        if missing or extra:
            raise StoreError(f"episode arrays do not match the store's keys "
                             f"(missing {sorted(missing)}, extra {sorted(extra)})")
        length = len(arrays["action"])
        for key, feat in features.items():
            a = arrays[key]
            if list(a.shape) != [length, *feat["shape"]] or a.dtype.name != feat["dtype"]:
                raise StoreError(f"episode array {key!r} is {a.shape} {a.dtype}, expected "
                                 f"{[length, *feat['shape']]} {feat['dtype']}")
        attrs.update(stored=True, length=length,
                     checksums={k: checksum(a) for k, a in arrays.items()},
                     stats={k: _stats.episode_stats(a) for k, a in arrays.items()})
        write_episode_group(tmp, arrays, attrs)
    else:
        attrs.update(stored=False, length=0, checksums={}, stats={})
        write_episode_group(tmp, {}, attrs)
    try:
        os.rename(tmp, final)
    except OSError:  # another writer committed the same attempt first
        shutil.rmtree(tmp, ignore_errors=True)
        return False
    return True


def damage_report(root: Path, bad: Mapping[int, str]) -> str:
    """The error text for damaged episodes: which, why, and the one command that repairs them."""
    lines = [f"{root}: {len(bad)} damaged episode(s), attempts {sorted(bad)}:"]
    lines += [f"  {msg}" for msg in list(bad.values())[:5]] + (["  ..."] if len(bad) > 5 else [])
    lines.append(f"repair: `tacbench dataset repair {root}` drops them; rerunning the same `tacbench collect` "
                 "then re-collects them (same seeds)")
    return "\n".join(lines)


def _short(v: Any, n: int = 120) -> str:
    s = json.dumps(v, sort_keys=True) if not isinstance(v, str) else repr(v)
    return s if len(s) <= n else s[: n - 3] + "..."

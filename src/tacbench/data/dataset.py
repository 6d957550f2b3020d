"""The training dataset: windows of observations and actions from an episode store (torch).

Sample i is anchored at global frame i (step t of episode e). It holds observation frames
t - To + 1 ... t and actions t + o ... t + o + Ta - 1 (o = ``action_offset``, by default
1 - To: the action window starts with the first observation frame, the diffusion-policy
convention). Indices outside the episode are clamped to its first or last frame (edge
padding) and flagged in ``obs_is_pad`` / ``action_is_pad``.

Image keys can be downsampled to a training resolution; the downsampled copy is computed once
and cached under ``DIR/cache`` (keyed by the episodes' checksums), then held in memory.
"""

from __future__ import annotations

import hashlib
import os
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from tacbench._deps import require
from tacbench.data import stats as _stats
from tacbench.data.features import Feature, FeatureSpec, kind_of, modality_of
from tacbench.data.store import EpisodeRecord, EpisodeStore, StoreError, checksum

torch = require("torch", "the training dataset")

_RESIZE_VERSION = 1  # bump when the resize method changes (invalidates caches)


@dataclass(frozen=True)
class DatasetConfig:
    """Attributes:
        path: the episode store directory.
        obs_keys: observation keys to serve (default: all of the store's).
        obs_horizon: observation frames per sample (To >= 1).
        action_horizon: action steps per sample (Ta >= 1).
        action_offset: first action step relative to the anchor (default ``1 - obs_horizon``).
        resize: {image or map key: (height, width)} training resolution (area averaging).
        success_only: serve only successful episodes.
        episodes: positions (after the success filter, in attempt order) of the episodes to
            serve, e.g. a train/validation split; default all.
        norm_mode: statistics used by :attr:`WindowDataset.normalizer`: ``minmax`` or ``meanstd``.
        normalize: apply the normaliser to low-dimensional observations and actions.
        cache_dir: where downsampled copies are cached (default ``<path>/cache``).
        allow_partial: serve a store whose collection has not finished.
        in_memory: hold full-resolution (not resized) images in memory; otherwise read them
            from the store per sample.
    """

    path: str = ""
    obs_keys: tuple[str, ...] | None = None
    obs_horizon: int = 2
    action_horizon: int = 16
    action_offset: int | None = None
    resize: Mapping[str, tuple[int, int]] = field(default_factory=dict)
    success_only: bool = True
    episodes: tuple[int, ...] | None = None
    norm_mode: str = "minmax"
    normalize: bool = False
    cache_dir: str | None = None
    allow_partial: bool = False
    in_memory: bool = True


def resize_frames(frames: np.ndarray, size: tuple[int, int], batch: int = 64) -> np.ndarray:
    """Resize (N, H, W, C) uint8 images or (N, H, W) float maps to ``size`` = (h, w) with area
    averaging (downscaling) or bilinear interpolation (upscaling); same layout and dtype."""
    frames = np.asarray(frames)
    h, w = size
    is_map = frames.ndim == 3
    out_shape = (len(frames), h, w) if is_map else (len(frames), h, w, frames.shape[-1])
    out = np.empty(out_shape, frames.dtype)
    down = h <= frames.shape[1] and w <= frames.shape[2]
    for i in range(0, len(frames), batch):
        x = torch.from_numpy(np.ascontiguousarray(frames[i : i + batch])).float()
        x = x[:, None] if is_map else x.permute(0, 3, 1, 2)
        if down:
            y = torch.nn.functional.interpolate(x, size=(h, w), mode="area")
        else:
            y = torch.nn.functional.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)
        y = y[:, 0] if is_map else y.permute(0, 2, 3, 1)
        if frames.dtype == np.uint8:
            y = y.round().clamp(0, 255)
        out[i : i + batch] = y.numpy().astype(frames.dtype)
    return out


class WindowDataset(torch.utils.data.Dataset):
    """Windows of (observations, actions) from an episode store; see the module docstring.

    Each item: ``{"obs": {key: (To, ...) float32}, "action": (Ta, A) float32,
    "obs_is_pad": (To,) bool, "action_is_pad": (Ta,) bool, "episode": int, "t": int}``.
    Images are served channel-first in [0, 1], maps as (To, 1, H, W) (C-channel maps (To, C, H, W)),
    vectors as (To, D).
    """

    def __init__(self, cfg: DatasetConfig):
        if cfg.obs_horizon < 1 or cfg.action_horizon < 1:
            raise ValueError(f"obs_horizon and action_horizon must be >= 1, "
                             f"got {cfg.obs_horizon}, {cfg.action_horizon}")
        if cfg.norm_mode not in ("minmax", "meanstd"):
            raise ValueError(f"norm_mode must be 'minmax' or 'meanstd', got {cfg.norm_mode!r}")
        self.cfg = cfg
        self.store = store = EpisodeStore.open(cfg.path)
        if not cfg.allow_partial and not store.complete:
            raise StoreError(
                f"{store.root} is a partial collection: its episode index (meta/) is missing or does not match "
                f"the {len(store.attempts())} attempts on disk (a collection was interrupted or is running); "
                "rerun the same `tacbench collect` command to finish it, or pass allow_partial=True"
            )
        recs = store.episodes(success_only=cfg.success_only)
        if cfg.episodes is not None:
            bad = [i for i in cfg.episodes if not 0 <= i < len(recs)]
            if bad:
                raise ValueError(f"episode positions {bad} out of range: the store serves {len(recs)} episodes")
            recs = [recs[i] for i in cfg.episodes]
        if not recs:
            raise StoreError(f"{store.root} has no {'successful ' if cfg.success_only else ''}episodes to serve")
        self.records: list[EpisodeRecord] = recs
        feats = store.features
        keys = list(cfg.obs_keys) if cfg.obs_keys is not None else store.observation_keys
        unknown = [k for k in keys if k not in store.observation_keys]
        if unknown:
            raise ValueError(f"unknown observation keys {unknown}; the store has {store.observation_keys}")
        bad_resize = [k for k in cfg.resize
                      if k not in keys or kind_of(feats[k]["shape"], feats[k]["dtype"]) == "low_dim"]
        if bad_resize:
            raise ValueError(f"resize keys {bad_resize} are not image/map keys among {keys}")
        self.obs_keys = keys
        lengths = np.array([r.length for r in recs], dtype=np.int64)
        self.episode_ends = np.cumsum(lengths)
        self.episode_starts = self.episode_ends - lengths
        self.action_offset = 1 - cfg.obs_horizon if cfg.action_offset is None else int(cfg.action_offset)

        self._data: dict[str, np.ndarray] = {}
        self._lazy: dict[str, list] = {}
        low = [k for k in [*keys, "action"] if kind_of(feats[k]["shape"], feats[k]["dtype"]) == "low_dim"]
        parts: dict[str, list[np.ndarray]] = {k: [] for k in low}
        for rec in recs:
            ep = store.read_episode(rec, keys=low)
            for k in low:
                parts[k].append(ep[k])
        for k in low:
            self._data[k] = np.concatenate(parts[k]).astype(np.float32, copy=False)
        stats = store.stats(recs)
        for k in keys:
            if k in low:
                continue
            if k in cfg.resize:
                self._data[k] = self._cached_resize(k, tuple(int(v) for v in cfg.resize[k]))
                stats[k] = _stats.aggregate([{k: _stats.episode_stats(self._data[k])}])[k]
            elif cfg.in_memory:
                self._data[k] = np.concatenate([store.read_episode(r, keys=[k])[k] for r in recs])
            else:
                self._lazy[k] = [store.arrays(r)[k] for r in recs]
        self.stats = stats
        self.normalizer = _stats.Normalizer({k: stats[k] for k in [*keys, "action"]}, mode=cfg.norm_mode)
        self.feature_spec = self._spec(feats)

    # --- construction helpers -------------------------------------------------------------------
    def _frame_shape(self, key: str) -> tuple[int, ...]:
        if key in self._data:
            return tuple(self._data[key].shape[1:])
        return tuple(self.store.features[key]["shape"])

    def _spec(self, feats: Mapping[str, Any]) -> FeatureSpec:
        obs = {}
        for k in self.obs_keys:
            f = feats[k]
            kind = kind_of(f["shape"], f["dtype"])
            shape = self._frame_shape(k)
            if kind == "image":
                served = (shape[2], shape[0], shape[1])
            elif kind == "map":  # (H, W) -> (1, H, W); (H, W, C) channels -> (C, H, W)
                served = (shape[2], shape[0], shape[1]) if len(shape) == 3 else (1, *shape)
            else:
                served = (int(np.prod(shape, dtype=np.int64)),)
            obs[k] = Feature(k, served, "float32", kind, modality_of(k, f["source"], kind),
                             tuple(f["shape"]), f["dtype"])
        a = feats["action"]
        action = Feature("action", (int(np.prod(a["shape"], dtype=np.int64)),), "float32", "low_dim", "action",
                         tuple(a["shape"]), a["dtype"])
        return FeatureSpec(obs=obs, action=action, obs_horizon=self.cfg.obs_horizon,
                           action_horizon=self.cfg.action_horizon, action_offset=self.action_offset, fps=self.store.fps)

    def _cached_resize(self, key: str, size: tuple[int, int]) -> np.ndarray:
        h = hashlib.blake2b(digest_size=8)
        h.update(f"{key}:{size}:{_RESIZE_VERSION}".encode())
        for r in self.records:
            h.update(f"{r.attempt}:{r.attrs['checksums'][key]}".encode())
        cache_dir = Path(self.cfg.cache_dir) if self.cfg.cache_dir else self.store.root / "cache"
        path = cache_dir / f"{key}_{size[0]}x{size[1]}_{h.hexdigest()}.npy"
        # The file name is keyed by the source episodes' checksums; the sidecar holds the
        # cache's own checksum, so a damaged cache (truncated, zeroed, edited) is rebuilt.
        sidecar = path.with_name(path.name + ".blake2b")
        if path.exists() and sidecar.exists():
            try:
                arr = np.load(path, allow_pickle=False)
                if len(arr) == int(self.episode_ends[-1]) and checksum(arr) == sidecar.read_text().strip():
                    return arr
            except (OSError, ValueError):
                pass  # damaged cache: rebuild
        arr = np.concatenate([resize_frames(self.store.read_episode(r, keys=[key])[key], size)
                              for r in self.records])
        cache_dir.mkdir(parents=True, exist_ok=True)
        tag = uuid.uuid4().hex[:8]
        tmp, tmp_sum = cache_dir / f".{path.name}.{tag}.npy", cache_dir / f".{sidecar.name}.{tag}"
        np.save(tmp, arr)
        tmp_sum.write_text(checksum(arr))
        os.replace(tmp_sum, sidecar)
        os.replace(tmp, path)
        return arr

    # --- Dataset API --------------------------------------------------------------------------
    def __len__(self) -> int:
        return int(self.episode_ends[-1])

    def window(self, index: int) -> tuple[int, int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(episode position, step t, obs frame indices, obs pad mask, action frame indices,
        action pad mask); indices are global frame indices."""
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        ep = int(np.searchsorted(self.episode_ends, index, side="right"))
        start, end = int(self.episode_starts[ep]), int(self.episode_ends[ep])
        t = index - start
        length = end - start
        obs_t = t - self.cfg.obs_horizon + 1 + np.arange(self.cfg.obs_horizon)
        act_t = t + self.action_offset + np.arange(self.cfg.action_horizon)
        obs_pad = (obs_t < 0) | (obs_t >= length)
        act_pad = (act_t < 0) | (act_t >= length)
        return ep, t, start + np.clip(obs_t, 0, length - 1), obs_pad, start + np.clip(act_t, 0, length - 1), act_pad

    def _frames(self, key: str, ep: int, idx: np.ndarray) -> np.ndarray:
        if key in self._data:
            return self._data[key][idx]
        arr = self._lazy[key][ep]
        local = idx - int(self.episode_starts[ep])
        uniq, inv = np.unique(local, return_inverse=True)
        return np.asarray(arr.get_orthogonal_selection((uniq,)))[inv]

    def __getitem__(self, index: int) -> dict[str, Any]:
        ep, t, obs_idx, obs_pad, act_idx, act_pad = self.window(int(index))
        obs = {}
        for k in self.obs_keys:
            feat = self.feature_spec.obs[k]
            x = self._frames(k, ep, obs_idx)
            if feat.kind == "image":
                # (T, C, H, W) contiguous, not a channels-last view (see tacbench._torch)
                x = torch.from_numpy(np.ascontiguousarray(x.transpose(0, 3, 1, 2))).float().div_(255.0)
            elif feat.kind == "map":
                x = x.transpose(0, 3, 1, 2) if x.ndim == 4 else x[:, None]
                x = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
            else:
                x = x.reshape(len(obs_idx), -1)
                if self.cfg.normalize:
                    x = self.normalizer.normalize(k, x)
                x = torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))
            obs[k] = x
        action = self._data["action"][act_idx]
        if self.cfg.normalize:
            action = self.normalizer.normalize("action", action)
        return {
            "obs": obs,
            "action": torch.from_numpy(np.ascontiguousarray(action, dtype=np.float32)),
            "obs_is_pad": torch.from_numpy(obs_pad),
            "action_is_pad": torch.from_numpy(act_pad),
            "episode": ep,
            "t": t,
        }


def training_resize(store, camera_size: tuple[int, int] | None,
                    tactile_size: tuple[int, int] | None) -> dict[str, tuple[int, int]]:
    """``DatasetConfig.resize`` for a trainer's image sizes: every image key of ``store`` (an
    :class:`~tacbench.data.store.EpisodeStore`) to ``tactile_size`` if it is an optical tactile
    image, else to ``camera_size`` (None: as stored; pressure maps are not images)."""
    from tacbench.data.features import kind_of, modality_of

    resize = {}
    for key in store.observation_keys:
        f = store.features[key]
        kind = kind_of(f["shape"], f["dtype"])
        if kind != "image":
            continue
        size = tactile_size if modality_of(key, f["source"], kind) == "tactile" else camera_size
        if size is not None:
            resize[key] = tuple(size)
    return resize


def episode_split(n: int, val_fraction: float = 0.1, seed: int = 0) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(train, validation) episode positions for ``DatasetConfig.episodes``: a seeded random
    ``val_fraction`` of ``n`` episodes (at least one if n > 1) is held out."""
    if not 0 <= val_fraction < 1:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    order = np.random.default_rng(seed).permutation(n)
    n_val = 0 if n < 2 or val_fraction == 0 else max(1, int(round(n * val_fraction)))
    return tuple(sorted(int(i) for i in order[n_val:])), tuple(sorted(int(i) for i in order[:n_val]))


def default_collate(samples: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Stack samples into a batch (what torch's default collate does, without its dispatch)."""
    return {
        "obs": {k: torch.stack([s["obs"][k] for s in samples]) for k in samples[0]["obs"]},
        "action": torch.stack([s["action"] for s in samples]),
        "obs_is_pad": torch.stack([s["obs_is_pad"] for s in samples]),
        "action_is_pad": torch.stack([s["action_is_pad"] for s in samples]),
        "episode": torch.tensor([s["episode"] for s in samples]),
        "t": torch.tensor([s["t"] for s in samples]),
    }

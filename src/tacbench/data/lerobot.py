"""Export an episode store to the LeRobotDataset v3.0 on-disk format, offline.

LeRobot itself is not needed to write the files (pyarrow, pandas and ffmpeg are). It is not a
dependency because its torch pins differ from ours (lerobot 0.4.4: Python >= 3.10, torch < 2.11),
so it lives in a venv of its own: ``benchmarks/lerobot_venv.sh`` makes one with
``lerobot-dataset`` 0.4.4 (LeRobot 0.4.4's dataset code), and tests/data/test_lerobot_load.py
(slow) loads exports there with ``LeRobotDataset(repo_id, root=OUT)`` offline and compares what
it serves with the store (see docs/datasets.md). The layout::

    OUT/meta/info.json                       codebase_version "v3.0", features, fps, paths
    OUT/meta/stats.json                      per-feature min/max/mean/std/count
    OUT/meta/tasks.parquet                   task string (index) -> task_index
    OUT/meta/episodes/chunk-000/file-000.parquet   one row per episode (lengths, file
                                             indices, video time ranges, per-episode stats)
    OUT/data/chunk-000/file-000.parquet      one row per frame (non-image features)
    OUT/videos/<key>/chunk-000/file-000.mp4  image features, episodes concatenated (H.264)

Mapping: ``proprio`` -> ``observation.state``; (H, W, 3) uint8 images (camera, optical
tactile) -> ``observation.images.<key>`` videos; (H, W) maps (FlexiTac) ->
``observation.<key>`` flattened to H*W float32 (the original shape is in the feature's
``info``); other vectors -> ``observation.<key>``; ``action``; ``reward`` ->
``next.reward``; ``success`` -> ``next.success``; ``next.done`` on the last frame.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tacbench._deps import require
from tacbench.data import stats as _stats
from tacbench.data.features import kind_of
from tacbench.data.store import EpisodeStore, StoreError

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILE_MB = 100
VIDEO_FILE_MB = 200
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"


@dataclass(frozen=True)
class ExportConfig:
    """Attributes:
        path: the episode store directory.
        out: the LeRobot dataset directory to create (must not exist or be empty).
        repo_id: dataset id recorded for LeRobot (default ``tacbench/<task>_<sensor>``).
        success_only: export only successful episodes.
        robot_type: ``robot_type`` in info.json.
        crf: H.264 constant rate factor of the videos (lower = better quality, bigger).
        overwrite: replace ``out`` if it exists.
    """

    path: str = ""
    out: str = ""
    repo_id: str | None = None
    success_only: bool = True
    robot_type: str = "franka_panda"
    crf: int = 18
    overwrite: bool = False


def _name(key: str, kind: str) -> str:
    if kind == "image":
        return f"observation.images.{key}"
    return "observation.state" if key == "proprio" else f"observation.{key}"


def _index_of(chunk_file: tuple[int, int]) -> tuple[int, int]:
    chunk, file = chunk_file
    return (chunk + 1, 0) if file + 1 >= CHUNKS_SIZE else (chunk, file + 1)


class _VideoFiles:
    """Consecutive mp4 files of one video key; a new file starts past VIDEO_FILE_MB."""

    def __init__(self, root: Path, key: str, fps: float, crf: int):
        self.root, self.key, self.fps, self.crf = root, key, fps, crf
        self.chunk_file = (0, 0)
        self.writer = None
        self.frames_in_file = 0
        self.path: Path | None = None

    def _open(self) -> None:
        imageio = require("imageio", "writing LeRobot videos")
        require("imageio_ffmpeg", "writing LeRobot videos")
        c, f = self.chunk_file
        self.path = self.root / VIDEO_PATH.format(video_key=self.key, chunk_index=c, file_index=f)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        # Keyframe every 2 frames (as LeRobot encodes) so that decoding by timestamp seeks fast.
        self.writer = imageio.get_writer(self.path, fps=self.fps, codec="libx264", quality=None,
                                         pixelformat="yuv420p", macro_block_size=1,
                                         ffmpeg_params=["-g", "2", "-crf", str(self.crf)])
        self.frames_in_file = 0

    def add_episode(self, frames: np.ndarray) -> dict[str, Any]:
        if (self.writer is not None and self.path.exists()
                and self.path.stat().st_size > VIDEO_FILE_MB * 1024 * 1024):
            self.writer.close()
            self.writer = None
            self.chunk_file = _index_of(self.chunk_file)
        if self.writer is None:
            self._open()
        start = self.frames_in_file / self.fps
        for frame in frames:
            self.writer.append_data(np.ascontiguousarray(frame))
        self.frames_in_file += len(frames)
        c, f = self.chunk_file
        return {f"videos/{self.key}/chunk_index": c, f"videos/{self.key}/file_index": f,
                f"videos/{self.key}/from_timestamp": start,
                f"videos/{self.key}/to_timestamp": self.frames_in_file / self.fps}

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def _lerobot_stats(s: dict[str, Any], kind: str, dims: int) -> dict[str, Any]:
    """Our statistics in LeRobot's layout: images per channel as (C, 1, 1) in [0, 1]."""
    if kind == "image":
        return {k: [[[v / 255.0]] for v in s[k]] for k in ("min", "max", "mean", "std")} | {"count": [s["count"]]}
    out = {k: list(s[k]) for k in ("min", "max", "mean", "std")}
    if kind == "map":  # one statistic (or one per channel) broadcast to the row-major flattened entries
        out = {k: v * (dims // len(v)) for k, v in out.items()}
    return out | {"count": [s["count"]]}


def _plain_stats(x: np.ndarray) -> dict[str, Any]:
    x = np.asarray(x, dtype=np.float64).reshape(len(x), -1)
    return {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(),
            "std": x.std(0).tolist(), "count": [len(x)]}


def run(cfg: ExportConfig) -> dict[str, Any]:
    """Write the LeRobot v3.0 dataset; returns a summary (paths, episodes, frames)."""
    pa = require("pyarrow", "the LeRobot exporter")
    pq = require("pyarrow.parquet", "the LeRobot exporter")
    pd = require("pandas", "the LeRobot exporter")
    if not cfg.out:
        raise ValueError("out (the LeRobot dataset directory) must be given")
    store = EpisodeStore.open(cfg.path)
    recs = store.episodes(success_only=cfg.success_only)
    if not recs:
        raise StoreError(f"{store.root} has no {'successful ' if cfg.success_only else ''}episodes to export")
    out = Path(cfg.out)
    if out.exists() and any(out.iterdir()):
        if not cfg.overwrite:
            raise ValueError(f"{out} exists and is not empty; choose another directory or pass overwrite")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    fps = store.fps
    task = store.meta.get("task_description") or store.task
    feats = store.features

    kinds = {k: kind_of(f["shape"], f["dtype"]) for k, f in feats.items()}
    video_keys = [k for k in store.observation_keys if kinds[k] == "image"]
    table_keys = [k for k in store.observation_keys if kinds[k] != "image"]
    features: dict[str, Any] = {}
    for k in video_keys:
        h, w, c = feats[k]["shape"]
        if h % 2 or w % 2 or c != 3:
            raise ValueError(f"{k!r} frames are {h}x{w}x{c}: H.264 (yuv420p) videos need RGB with even sizes")
        features[_name(k, "image")] = {
            "dtype": "video", "shape": [h, w, c], "names": ["height", "width", "channels"],
            "info": {"video.height": h, "video.width": w, "video.codec": "h264", "video.pix_fmt": "yuv420p",
                     "video.is_depth_map": False, "video.fps": fps, "video.channels": c, "has_audio": False},
        }
    dims = {}
    for k in [*table_keys, "action"]:
        dims[k] = int(np.prod(feats[k]["shape"], dtype=np.int64)) or 1
        entry = {"dtype": "float32", "shape": [dims[k]], "names": None}
        if kinds[k] == "map":
            entry["info"] = {"tacbench.shape": feats[k]["shape"],
                             "tacbench.layout": "row-major (height, width[, channels])"}
        features["action" if k == "action" else _name(k, kinds[k])] = entry
    features["next.reward"] = {"dtype": "float32", "shape": [1], "names": None}
    features["next.success"] = {"dtype": "bool", "shape": [1], "names": None}
    features["next.done"] = {"dtype": "bool", "shape": [1], "names": None}
    for k, dt in (("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"),
                  ("index", "int64"), ("task_index", "int64")):
        features[k] = {"dtype": dt, "shape": [1], "names": None}

    videos = {k: _VideoFiles(out, _name(k, "image"), fps, cfg.crf) for k in video_keys}
    columns: dict[str, list[np.ndarray]] = {name: [] for name in features if features[name]["dtype"] != "video"}
    episode_rows = []
    offset = 0
    try:
        for e, rec in enumerate(recs):
            ep = store.read_episode(rec)
            n = rec.length
            row: dict[str, Any] = {"episode_index": e, "tasks": [task], "length": n,
                                   "data/chunk_index": 0, "data/file_index": 0,
                                   "dataset_from_index": offset, "dataset_to_index": offset + n}
            for k in video_keys:
                row.update(videos[k].add_episode(ep[k]))
            for k in table_keys:
                columns[_name(k, kinds[k])].append(ep[k].reshape(n, -1).astype(np.float32))
            columns["action"].append(ep["action"].reshape(n, -1).astype(np.float32))
            columns["next.reward"].append(ep["reward"].astype(np.float32))
            columns["next.success"].append(ep["success"].astype(bool))
            done = np.zeros(n, bool)
            done[-1] = True
            columns["next.done"].append(done)
            columns["timestamp"].append((np.arange(n) / fps).astype(np.float32))
            columns["frame_index"].append(np.arange(n, dtype=np.int64))
            columns["episode_index"].append(np.full(n, e, np.int64))
            columns["index"].append(offset + np.arange(n, dtype=np.int64))
            columns["task_index"].append(np.zeros(n, np.int64))
            ep_stats = {k: _stats.aggregate([{k: rec.attrs["stats"][k]}])[k] for k in feats}
            for k in feats:
                name = ({"action": "action", "reward": "next.reward", "success": "next.success"}.get(k)
                        or _name(k, kinds[k]))
                for stat, v in _lerobot_stats(ep_stats[k], kinds[k], dims.get(k, 1)).items():
                    row[f"stats/{name}/{stat}"] = v
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
            episode_rows.append(row)
            offset += n
    finally:
        for v in videos.values():
            v.close()

    # Frames table (one file: the non-image data of Tac-Bench datasets is far below 100 MB).
    arrays, names = [], []
    for name, parts in columns.items():
        x = np.concatenate(parts)
        if x.ndim == 2:
            arrays.append(pa.FixedSizeListArray.from_arrays(pa.array(x.reshape(-1)), x.shape[1]))
        else:
            arrays.append(pa.array(x))
        names.append(name)
    data_path = out / DATA_PATH.format(chunk_index=0, file_index=0)
    data_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_arrays(arrays, names=names), data_path)
    ep_path = out / EPISODES_PATH.format(chunk_index=0, file_index=0)
    ep_path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.Table.from_pylist(episode_rows), ep_path)
    pd.DataFrame({"task_index": [0]}, index=pd.Index([task], name="task")).to_parquet(out / "meta" / "tasks.parquet")

    # Dataset statistics.
    agg = store.stats(recs)
    stats: dict[str, Any] = {}
    for k in feats:
        name = {"action": "action", "reward": "next.reward", "success": "next.success"}.get(k) or _name(k, kinds[k])
        stats[name] = _lerobot_stats(agg[k], kinds[k], dims.get(k, 1))
    for name in ("next.done", "timestamp", "frame_index", "episode_index", "index", "task_index"):
        stats[name] = _plain_stats(np.concatenate(columns[name]))
    (out / "meta" / "stats.json").write_text(json.dumps(stats, indent=2))

    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": cfg.robot_type,
        "total_episodes": len(recs),
        "total_frames": offset,
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_MB,
        "video_files_size_in_mb": VIDEO_FILE_MB,
        "fps": int(round(fps)) if float(fps).is_integer() else fps,
        "splits": {"train": f"0:{len(recs)}"},
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if video_keys else None,
        "features": features,
        "tacbench": {"repo_id": cfg.repo_id or f"tacbench/{store.task}_{store.sensor}", "task": store.task,
                     "sensor": store.sensor, "source": str(store.root), "attempts": [r.attempt for r in recs],
                     "seeds": [r.seed for r in recs], "tacbench_version": store.meta.get("tacbench_version")},
    }
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=2))
    return {"out": str(out), "episodes": len(recs), "frames": offset,
            "video_keys": [_name(k, "image") for k in video_keys], "repo_id": info["tacbench"]["repo_id"]}

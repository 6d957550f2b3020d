"""`tacbench dataset video`: replay one stored episode as a video (camera + tactile panels,
composed and written by :mod:`tacbench.video`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tacbench.data.store import EpisodeStore
from tacbench.video import compose_frame, write_video


@dataclass(frozen=True)
class VideoConfig:
    """Attributes:
        path: the episode store directory.
        episode: position of the episode among the stored ones (attempt order), from 0.
        out: video file (.mp4 or .gif); default ``<dataset name>_episode_<K>.mp4`` in the working directory.
        fps: frames per second (default: the data's control rate).
    """

    path: str = ""
    episode: int = 0
    out: str | None = None
    fps: float | None = None


def episode_observations(cfg: VideoConfig) -> tuple[list[dict[str, np.ndarray]], dict[str, Any]]:
    """The episode's per-frame observation dicts (image and map keys) and its record."""
    store = EpisodeStore.open(cfg.path)
    recs = store.episodes()
    if not 0 <= cfg.episode < len(recs):
        raise ValueError(f"episode {cfg.episode} out of range: {store.root} stores {len(recs)} episodes "
                         f"(0..{len(recs) - 1})")
    rec = recs[cfg.episode]
    keys = [k for k in store.observation_keys if len(store.features[k]["shape"]) >= 2]
    if not keys:
        raise ValueError(f"{store.root} has no image observations to show (keys: {store.observation_keys})")
    data = store.read_episode(rec, keys=keys)
    frames = [{k: data[k][t] for k in keys} for t in range(rec.length)]
    return frames, {"attempt": rec.attempt, "seed": rec.seed, "length": rec.length, "success": rec.success,
                    "fps": store.fps}


def run(cfg: VideoConfig) -> dict[str, Any]:
    """Write the video of episode ``cfg.episode``."""
    obs, rec = episode_observations(cfg)
    out = cfg.out or f"{Path(cfg.path).resolve().name}_episode_{cfg.episode:04d}.mp4"
    path = write_video([compose_frame(o) for o in obs], out, cfg.fps or rec["fps"])
    return {**rec, "episode": cfg.episode, "video": str(path), "frames": len(obs)}

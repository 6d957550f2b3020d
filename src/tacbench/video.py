"""Compose camera and tactile panels into video frames; write videos.

Below every layer that shows observations (``data``: episode replays, ``worldmodels``: prediction
videos, ``evaluation``: rollout videos), so all of them use this one copy.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tacbench._deps import require

# A perceptually ordered dark-blue -> teal -> yellow ramp for pressure maps (5 knots, RGB 0-255).
_RAMP = np.array([[20, 18, 60], [40, 70, 140], [30, 150, 140], [140, 200, 70], [250, 230, 40]], dtype=float)


def colorize(values: np.ndarray) -> np.ndarray:
    """Map (H, W) values in [0, 1] to (H, W, 3) uint8 with a fixed colour ramp."""
    v = np.clip(np.asarray(values, dtype=float), 0.0, 1.0) * (len(_RAMP) - 1)
    i = np.minimum(v.astype(int), len(_RAMP) - 2)
    t = (v - i)[..., None]
    return ((1 - t) * _RAMP[i] + t * _RAMP[i + 1]).astype(np.uint8)


def _resize_nearest(img: np.ndarray, height: int) -> np.ndarray:
    h, w = img.shape[:2]
    width = max(1, int(round(w * height / h)))
    rows = np.minimum((np.arange(height) * h / height).astype(int), h - 1)
    cols = np.minimum((np.arange(width) * w / width).astype(int), w - 1)
    return img[rows][:, cols]


def tactile_panel(tactile: np.ndarray) -> np.ndarray | None:
    """A tactile observation as an RGB image: optical images pass through, 2-D maps (FlexiTac
    in [0, 1], ``depth``, ``marker_flow`` rows) are colour-mapped as they are, a ``force_field``
    (H, W, 3) float shows its normal channel scaled to its maximum; None for a vector
    (``summary``), which has no picture."""
    t = np.asarray(tactile)
    if t.ndim == 3 and t.shape[-1] == 3 and t.dtype == np.uint8:
        return t
    if t.ndim == 2:
        return colorize(t)
    if t.ndim == 3 and t.shape[-1] == 3:
        top = float(t[..., 0].max())
        return colorize(t[..., 0] / top if top > 0 else t[..., 0])
    if t.ndim == 1:
        return None
    raise ValueError(f"cannot display a tactile array of shape {t.shape} and dtype {t.dtype}")


def compose_frame(obs: dict[str, np.ndarray], camera: np.ndarray | None = None) -> np.ndarray:
    """Camera image with the tactile panels to its right (every ``tactile_*`` key, in the
    observation's order: left then right pad; four on ALOHA), same height (224 px tall, panels
    only, when there is no camera)."""
    cam = obs.get("rgb") if camera is None else camera
    tactile = [p for p in (tactile_panel(obs[k]) for k in obs if k.startswith("tactile_")) if p is not None]
    if cam is None and not tactile:
        raise ValueError("compose_frame needs a camera image or tactile observations")
    h = cam.shape[0] if cam is not None else 224
    gap = np.full((h, 4, 3), 255, dtype=np.uint8)
    panels = [] if cam is None else [cam]
    for t in tactile:
        panels += [gap, _resize_nearest(t, h)]
    return np.concatenate(panels if cam is not None else panels[1:], axis=1)


def write_video(frames: list[np.ndarray], path: str | Path, fps: float) -> Path:
    """Write (H, W, 3) uint8 frames to ``path`` (.mp4 via ffmpeg, or .gif)."""
    imageio = require("imageio", "writing videos")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not frames:
        raise ValueError("no frames to write")
    if path.suffix.lower() == ".gif":
        imageio.mimsave(path, frames, duration=1000.0 / fps, loop=0)
    else:
        require("imageio_ffmpeg", "writing mp4 videos")
        # Even sizes for yuv420p.
        h, w = frames[0].shape[:2]
        frames = [f[: h - h % 2, : w - w % 2] for f in frames]
        imageio.mimsave(path, frames, fps=fps, codec="libx264", quality=8, macro_block_size=1)
    return path

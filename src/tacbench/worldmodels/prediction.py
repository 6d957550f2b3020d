"""The FVD inputs of the world-model protocol (:mod:`tacbench.worldmodels.protocol`): real
held-out windows and the model's rollouts from their first frames under the recorded actions,
and the prediction videos (real | imagined). The distances: :mod:`tacbench.worldmodels.frechet`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from tacbench._deps import require
from tacbench.video import write_video

torch = require("torch", "the world-model protocol")

if TYPE_CHECKING:
    from tacbench.worldmodels.protocol import WMEvalConfig


def prediction_windows(wm, info, clip_len: int, n_clips: int, device="cpu") -> dict[str, np.ndarray]:
    """Real and imagined windows of ``clip_len`` frames from the held-out episodes: uint8
    (N, T, H, W, C) per frame key, as {"real/<key>": ..., "fake/<key>": ...}."""
    from tacbench.data.dataset import default_collate
    from tacbench.worldmodels.train import dataset, valid_indices

    val = tuple(info["split"]["val"]) or tuple(info["split"]["train"])
    ds = dataset(info["train_cfg"], val, horizon=clip_len - 1)
    index = valid_indices(ds)
    if not index:
        raise ValueError(f"no held-out episode is {clip_len} frames long; use a smaller clip_len")
    picks = [index[int(i)] for i in np.linspace(0, len(index) - 1, min(n_clips, len(index)))]
    keys = wm.frame_keys()
    out: dict[str, list[np.ndarray]] = {}
    for i in range(0, len(picks), 16):
        batch = default_collate([ds[j] for j in picks[i : i + 16]])
        obs = {k: batch["obs"][k].to(device) for k in keys}
        pred = wm.rollout({k: obs[k][:, 0] for k in keys}, batch["action"].to(device))
        for k in keys:
            real = obs[k]
            fake = torch.cat([real[:, :1], pred[k]], 1)
            for tag, x in (("real", real), ("fake", fake)):
                u8 = (x.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 1, 3, 4, 2).cpu().numpy()
                out.setdefault(f"{tag}/{k}", []).append(u8)
    return {k: np.concatenate(v) for k, v in out.items()}


def _video_frame(windows: dict[str, np.ndarray], i: int, t: int, scale: int = 4) -> np.ndarray:
    """One frame of a prediction video: rows real / imagined, columns camera and tactile."""
    rows = []
    for tag in ("real", "fake"):
        tiles = [windows[k][i, t] for k in windows if k.startswith(tag + "/")]
        h = max(x.shape[0] for x in tiles)
        tiles = [np.repeat(x, 3, axis=-1) if x.shape[-1] == 1 else x[..., :3] for x in tiles]
        tiles = [np.pad(x, ((0, h - x.shape[0]), (0, 2), (0, 0))) for x in tiles]
        rows.append(np.concatenate(tiles, 1))
    img = np.concatenate([rows[0], np.zeros((2, rows[0].shape[1], 3), np.uint8), rows[1]], 0)
    return np.repeat(np.repeat(img, scale, 0), scale, 1)


def write_prediction_videos(windows: dict[str, np.ndarray], folder: Path, n: int, fps: float = 10.0) -> list[str]:
    """mp4 files of real (top) vs imagined (bottom) camera and tactile frames."""
    first = next(iter(windows.values()))
    return [str(write_video([_video_frame(windows, i, t) for t in range(first.shape[1])],
                            folder / f"prediction_{i:02d}.mp4", fps))
            for i in range(min(n, len(first)))]


def measure_fvd(wm, info, cfg: WMEvalConfig, videos: Path) -> dict[str, Any]:
    """FVD of the camera and the tactile FD of the tactile windows (the results' ``fvd``,
    ``tactile_fd``, ``fvd_clips``, ``clip_len``, ``fvd_resolution``), with ``cfg.videos``
    prediction videos written to the folder ``videos``."""
    from tacbench.worldmodels.frechet import fvd, tactile_fd

    res: dict[str, Any] = {}
    win = prediction_windows(wm, info, cfg.clip_len, cfg.fvd_clips, cfg.device)
    res["fvd"] = float(fvd(win["real/rgb"], win["fake/rgb"], clip_len=cfg.clip_len, device=cfg.device,
                           progress=cfg.progress))
    tac = [k.split("/", 1)[1] for k in win if k.startswith("real/") and k != "real/rgb"]
    if tac:
        real = np.concatenate([win[f"real/{k}"] for k in tac], axis=3)
        fake = np.concatenate([win[f"fake/{k}"] for k in tac], axis=3)
        res["tactile_fd"] = float(tactile_fd(real, fake))
    res["fvd_clips"], res["clip_len"] = len(win["real/rgb"]), cfg.clip_len
    res["fvd_resolution"] = list(win["real/rgb"].shape[2:4])
    res["prediction_videos"] = write_prediction_videos(win, videos, cfg.videos)
    return res

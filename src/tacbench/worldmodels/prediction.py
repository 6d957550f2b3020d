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
    from tacbench.worldmodels.config import WMEvalConfig


def prediction_windows(wm, info, clip_len: int, n_clips: int, device="cpu", split: str = "val",
                       imagine: bool = True) -> dict[str, np.ndarray]:
    """Real and (with ``imagine``) imagined windows of ``clip_len`` frames from the held-out
    (``split="val"``) or the training episodes: uint8 (N, T, H, W, C) per frame key, as
    {"real/<key>": ..., "fake/<key>": ...}, N = ``n_clips`` evenly spaced windows or all there are."""
    from tacbench.data.dataset import default_collate
    from tacbench.worldmodels.train import dataset, valid_indices

    episodes = tuple(info["split"][split]) or tuple(info["split"]["train"])
    ds = dataset(info["train_cfg"], episodes, horizon=clip_len - 1)
    index = valid_indices(ds)
    if not index:
        raise ValueError(f"no {split} episode is {clip_len} frames long; use a smaller clip_len")
    picks = [index[int(i)] for i in np.linspace(0, len(index) - 1, min(n_clips, len(index)))]
    keys = wm.frame_keys()
    out: dict[str, list[np.ndarray]] = {}
    for i in range(0, len(picks), 16):
        batch = default_collate([ds[j] for j in picks[i : i + 16]])
        obs = {k: batch["obs"][k].to(device) for k in keys}
        pred = wm.rollout({k: obs[k][:, 0] for k in keys}, batch["action"].to(device)) if imagine else None
        for k in keys:
            real = obs[k]
            pairs = [("real", real)]
            if imagine:
                pairs.append(("fake", torch.cat([real[:, :1], pred[k]], 1)))
            for tag, x in pairs:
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


def tactile_references(info, references: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The no-contact tactile frames (``env.tactile_reference()``) in the windows' layout: uint8
    (H, W, C) at the model's resolution, for the tactile keys the model imagines."""
    from tacbench.policies.runner import frame_to_tensor

    spec, norm = info["spec"], info["normalizer"]
    out = {}
    for k, ref in references.items():
        if k in spec.obs:
            x = torch.from_numpy(frame_to_tensor(spec, norm, k, ref))
            out[k] = (x.clamp(0, 1) * 255).round().to(torch.uint8).permute(1, 2, 0).numpy()
    return out


def bootstrap_fvd(real: np.ndarray, fake: np.ndarray, n: int = 200, seed: int = 0) -> list[float]:
    """95% percentile interval of the Frechet distance between I3D features ``real`` and
    ``fake`` (N, D), resampling the N clips with replacement (each resample keeps a clip's real
    and imagined windows together)."""
    from tacbench.worldmodels.frechet import frechet_distance_from_features

    rng = np.random.default_rng(seed)
    vals = []
    for _ in range(n):
        i = rng.integers(0, len(real), len(real))
        vals.append(frechet_distance_from_features(real[i], fake[i]))
    return [float(np.percentile(vals, 2.5)), float(np.percentile(vals, 97.5))]


def measure_fvd(wm, info, cfg: WMEvalConfig, videos: Path, references: dict[str, np.ndarray] | None = None
                ) -> dict[str, Any]:
    """FVD of the camera with its bootstrap interval and floor, the tactile FD and the
    phantom-contact metric of the tactile windows (the results' ``fvd``, ``fvd_ci``,
    ``fvd_real_floor``, ``tactile_fd``, ``phantom_contact``, ``fvd_clips``, ``clip_len``,
    ``fvd_resolution``), with ``cfg.videos`` prediction videos written to the folder ``videos``.

    ``fvd_real_floor`` is the FVD between the held-out real windows and as many real windows
    from the training episodes: what a perfect model would score at this clip count (FVD is
    biased upward for small sets). ``references``: the env's no-contact tactile frames
    (``env.tactile_reference()``), needed for ``phantom_contact``."""
    from tacbench.worldmodels.contact import phantom_contact
    from tacbench.worldmodels.frechet import frechet_distance_from_features, i3d_features, load_i3d, tactile_fd

    res: dict[str, Any] = {}
    win = prediction_windows(wm, info, cfg.clip_len, cfg.fvd_clips, cfg.device)
    model = load_i3d(cfg.device)
    kw = {"clip_len": cfg.clip_len, "model": model, "progress": cfg.progress}
    real, fake = i3d_features(win["real/rgb"], **kw), i3d_features(win["fake/rgb"], **kw)
    res["fvd"] = float(frechet_distance_from_features(real, fake))
    res["fvd_ci"] = bootstrap_fvd(real, fake)
    held = prediction_windows(wm, info, cfg.clip_len, len(win["real/rgb"]), cfg.device, split="train", imagine=False)
    res["fvd_real_floor"] = float(frechet_distance_from_features(real, i3d_features(held["real/rgb"], **kw)))
    res["fvd_floor_clips"] = len(held["real/rgb"])
    tac = [k.split("/", 1)[1] for k in win if k.startswith("real/") and k != "real/rgb"]
    if tac:
        real_t = np.concatenate([win[f"real/{k}"] for k in tac], axis=3)
        fake_t = np.concatenate([win[f"fake/{k}"] for k in tac], axis=3)
        res["tactile_fd"] = float(tactile_fd(real_t, fake_t))
        refs = tactile_references(info, references or {})
        if all(k in refs for k in tac):
            res["phantom_contact"] = phantom_contact(win, {k: refs[k] for k in tac})
    res["fvd_clips"], res["clip_len"] = len(win["real/rgb"]), cfg.clip_len
    res["fvd_resolution"] = list(win["real/rgb"].shape[2:4])
    res["prediction_videos"] = write_prediction_videos(win, videos, cfg.videos)
    return res

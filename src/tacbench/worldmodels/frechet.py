"""Frechet distances between sets of videos (FVD, with I3D) and of tactile sequences.

The Frechet distance between two Gaussians ``N(mu1, S1)`` and ``N(mu2, S2)`` is::

    |mu1 - mu2|^2 + tr(S1) + tr(S2) - 2 tr((S1 S2)^{1/2})

and the metrics here fit one Gaussian to each set's feature vectors (mean and unbiased
covariance) and report that distance. ``S1 S2`` is not symmetric, so instead of a general
matrix square root (``scipy.linalg.sqrtm``; scipy is not a dependency) we use the identity
``tr((S1 S2)^{1/2}) = tr((A S2 A)^{1/2})`` with ``A = S1^{1/2}``: ``A S2 A`` is symmetric positive
semi-definite (it is similar to ``S1 S2``), so its eigenvalues come from ``numpy.linalg.eigh``,
in float64, with the tiny negative ones that rounding produces clipped to zero. That stays
exact when the covariances are singular, which they are whenever there are fewer samples than
feature dimensions (for example 16 videos and 400 logits).

Only numpy is needed for :func:`frechet_distance` and :func:`tactile_fd`; :func:`fvd` needs
torch and the I3D weights (:mod:`tacbench.worldmodels.i3d`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from typing import Any

import numpy as np

# --------------------------------------------------------------------------- Frechet distance


def feature_statistics(features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and unbiased covariance (``ddof=1``) of ``(N, D)`` features, in float64; N >= 2."""
    feats = np.asarray(features, dtype=np.float64)
    if feats.ndim != 2:
        raise ValueError(f"features must be (N, D), got shape {feats.shape}")
    if feats.shape[0] < 2:
        raise ValueError(f"a covariance needs at least 2 samples, got {feats.shape[0]}")
    if not np.all(np.isfinite(feats)):
        raise ValueError("features contain NaN or infinity")
    return feats.mean(axis=0), np.cov(feats, rowvar=False, ddof=1).reshape(feats.shape[1], feats.shape[1])


def _psd_sqrt(sigma: np.ndarray) -> np.ndarray:
    """Symmetric square root of a symmetric positive semi-definite matrix."""
    sym = 0.5 * (sigma + sigma.T)
    vals, vecs = np.linalg.eigh(sym)
    return (vecs * np.sqrt(np.clip(vals, 0.0, None))) @ vecs.T


def trace_sqrt_product(sigma1: np.ndarray, sigma2: np.ndarray) -> float:
    """``tr((S1 S2)^{1/2})`` for symmetric PSD ``S1``, ``S2``, via ``eigh(S1^{1/2} S2 S1^{1/2})``."""
    root1 = _psd_sqrt(np.asarray(sigma1, dtype=np.float64))
    inner = root1 @ np.asarray(sigma2, dtype=np.float64) @ root1
    vals = np.linalg.eigvalsh(0.5 * (inner + inner.T))
    return float(np.sqrt(np.clip(vals, 0.0, None)).sum())


def frechet_distance(mu1, sigma1, mu2, sigma2) -> float:
    """Frechet (2-Wasserstein squared) distance between ``N(mu1, sigma1)`` and ``N(mu2, sigma2)``.

    Rounding can make the value a hair below zero for identical inputs; it is clipped at 0.
    """
    mu1, mu2 = np.atleast_1d(np.asarray(mu1, np.float64)), np.atleast_1d(np.asarray(mu2, np.float64))
    s1, s2 = np.atleast_2d(np.asarray(sigma1, np.float64)), np.atleast_2d(np.asarray(sigma2, np.float64))
    d = mu1.shape[0]
    if mu1.shape != (d,) or mu2.shape != (d,) or s1.shape != (d, d) or s2.shape != (d, d):
        raise ValueError(
            f"shapes do not match: mu1 {mu1.shape}, sigma1 {s1.shape}, mu2 {mu2.shape}, sigma2 {s2.shape}"
        )
    diff = mu1 - mu2
    value = float(diff @ diff + np.trace(s1) + np.trace(s2) - 2.0 * trace_sqrt_product(s1, s2))
    return max(value, 0.0)


def frechet_distance_from_features(features1: np.ndarray, features2: np.ndarray) -> float:
    """Frechet distance between Gaussians fitted to two ``(N, D)`` feature sets."""
    return frechet_distance(*feature_statistics(features1), *feature_statistics(features2))


# --------------------------------------------------------------------------- FVD

_MODELS: dict[tuple[str, str], Any] = {}


def load_i3d(device: Any = None, weights: str | os.PathLike[str] | None = None):
    """The pretrained I3D on ``device`` (cached per weights file and device)."""
    from tacbench.worldmodels import i3d

    torch = i3d.torch
    path = str(weights) if weights is not None else str(i3d.find_weights())
    dev = torch.device(device if device is not None else "cpu")
    key = (os.path.realpath(path), str(dev))
    if key not in _MODELS:
        # channels-last 3D weights: about 12% less CPU time per clip, same results to ~1e-5
        _MODELS[key] = i3d.I3D.pretrained(path).to(dev, memory_format=torch.channels_last_3d)
    return _MODELS[key]


def i3d_features(
    videos: np.ndarray,
    *,
    model: Any = None,
    batch_size: int = 8,
    device: Any = None,
    clip_len: int = 16,
    clip_mode: str = "first",
    resolution: int = 224,
    features: str = "logits",
    progress: bool = False,
    weights: str | os.PathLike[str] | None = None,
) -> np.ndarray:
    """I3D embeddings ``(N, 400)`` (or ``(N, 1024)`` with ``features="pool"``) of uint8 videos.

    ``videos``: ``(N, T, H, W, 3)`` uint8. Each video is cut to ``clip_len`` frames
    (:func:`tacbench.worldmodels.i3d.select_clip`), resized to ``resolution`` (224 is the FVD
    standard; other sizes run, but their values are not comparable with published FVD) and
    scaled to [-1, 1], then fed through I3D ``batch_size`` clips at a time.
    """
    from tacbench.worldmodels import i3d

    torch = i3d.torch
    videos = np.asarray(videos)
    if videos.ndim != 5 or videos.shape[-1] != 3:
        raise ValueError(f"videos must be (N, T, H, W, 3) uint8, got shape {videos.shape}")
    if videos.dtype != np.uint8:
        raise TypeError(f"videos must be uint8 in [0, 255], got {videos.dtype}")
    if batch_size < 1:
        raise ValueError("batch_size must be >= 1")
    clips = i3d.select_clip(videos, clip_len, clip_mode)
    if model is None:
        model = load_i3d(device, weights)
    dev = next(model.parameters()).device  # inputs follow the model
    starts: Iterable[int] = range(0, clips.shape[0], batch_size)
    if progress:
        from tacbench._deps import require

        starts = require("tqdm", "progress bars").tqdm(list(starts), desc="I3D", unit="batch")
    out = []
    with torch.inference_mode():
        for start in starts:
            x = i3d.preprocess_videos(clips[start : start + batch_size], resolution, device=dev)
            out.append(model(x, features=features).double().cpu().numpy())
    return np.concatenate(out, axis=0)


def fvd(real_videos: np.ndarray, fake_videos: np.ndarray, **kwargs: Any) -> float:
    """Frechet Video Distance between two sets of uint8 videos ``(N, T, H, W, 3)``.

    Keyword arguments go to :func:`i3d_features` (``batch_size``, ``device``, ``clip_len``,
    ``clip_mode``, ``resolution``, ``features``, ``progress``, ``weights``, ``model``). The
    defaults (16-frame clips, 224x224, I3D Kinetics-400 logits) follow the reference FVD. FVD is
    biased upward for small sets; compare models at the same number of videos (the literature
    uses 256 or more).
    """
    real = i3d_features(real_videos, **kwargs)
    fake = i3d_features(fake_videos, **kwargs)
    return frechet_distance_from_features(real, fake)


# --------------------------------------------------------------------------- tactile FD


def _as_unit_float(seq: np.ndarray) -> np.ndarray:
    seq = np.asarray(seq)
    if seq.dtype == np.uint8:
        return seq.astype(np.float64) / 255.0
    if np.issubdtype(seq.dtype, np.floating):
        return seq.astype(np.float64)
    raise TypeError(f"tactile sequences must be uint8 or float in [0, 1], got {seq.dtype}")


def tactile_features(sequences: np.ndarray, time_bins: int = 8, grid: int = 4) -> np.ndarray:
    """Fixed, weight-free descriptors of tactile sequences.

    ``sequences``: ``(N, T, H, W, C)`` (optical sensors, uint8 RGB or float) or ``(N, T, H, W)``
    (FlexiTac 16x16 pressure maps); uint8 is scaled to [0, 1], floats are taken as given (pass
    normalised [0, 1] maps). For each frame ``t`` with grey level ``g_t`` (channel mean) and
    deviation from the first frame ``d_t = |g_t - g_0|`` (the first frame stands for the
    sensor at rest), the per-frame vector is:

    * per-channel mean and standard deviation (``2C``: brightness / pressure level, contrast);
    * mean ``|dg/dx|`` and ``|dg/dy|`` (2: edge content, i.e. contact geometry and markers);
    * mean and standard deviation of ``d_t`` (2: how much, and how unevenly, the pad changed);
    * the ``d_t``-weighted centroid in [-1, 1]^2 (2: where the contact is; its motion over
      time is what shear and slip look like);
    * mean ``|g_t - g_{t-1}|`` (1: motion energy, 0 for the first frame).

    The sequence is split into ``time_bins`` consecutive chunks of (nearly) equal length and each
    chunk's per-frame vectors are averaged (``T >= time_bins`` is required), which keeps the
    temporal profile (onset, press, release) while allowing different lengths. Appended is
    the ``grid x grid`` block average of the time-averaged deviation map (contact layout).
    Output: ``(N, time_bins * (2C + 7) + grid**2)`` float64.
    """
    seq = _as_unit_float(sequences)
    if seq.ndim == 4:
        seq = seq[..., None]
    if seq.ndim != 5:
        raise ValueError(f"tactile sequences must be (N, T, H, W, C) or (N, T, H, W), got {np.shape(sequences)}")
    n, t, h, w, c = seq.shape
    if t < time_bins:
        raise ValueError(f"sequences have {t} frames, fewer than time_bins={time_bins}")
    if h < grid or w < grid:
        raise ValueError(f"frames of {h}x{w} are smaller than the {grid}x{grid} layout grid")
    grey = seq.mean(axis=-1)  # (N, T, H, W)
    flat = seq.reshape(n, t, h * w, c)
    ch_mean, ch_std = flat.mean(axis=2), flat.std(axis=2)  # (N, T, C)
    gx = np.abs(np.diff(grey, axis=3)).mean(axis=(2, 3))
    gy = np.abs(np.diff(grey, axis=2)).mean(axis=(2, 3))
    dev = np.abs(grey - grey[:, :1])
    dev_mean, dev_std = dev.mean(axis=(2, 3)), dev.std(axis=(2, 3))
    ys, xs = np.linspace(-1.0, 1.0, h), np.linspace(-1.0, 1.0, w)
    mass = dev.sum(axis=(2, 3))
    safe = np.where(mass > 1e-12, mass, 1.0)
    cx = np.where(mass > 1e-12, (dev * xs[None, None, None, :]).sum(axis=(2, 3)) / safe, 0.0)
    cy = np.where(mass > 1e-12, (dev * ys[None, None, :, None]).sum(axis=(2, 3)) / safe, 0.0)
    motion = np.concatenate([np.zeros((n, 1)), np.abs(np.diff(grey, axis=1)).mean(axis=(2, 3))], axis=1)
    per_frame = np.concatenate(
        [ch_mean, ch_std, gx[..., None], gy[..., None], dev_mean[..., None], dev_std[..., None],
         cx[..., None], cy[..., None], motion[..., None]],
        axis=-1,
    )  # (N, T, 2C + 7)
    binned = np.stack([chunk.mean(axis=1) for chunk in np.array_split(per_frame, time_bins, axis=1)], axis=1)
    mean_dev = dev.mean(axis=1)  # (N, H, W)
    rows, cols = np.array_split(np.arange(h), grid), np.array_split(np.arange(w), grid)
    layout = np.stack([mean_dev[:, r][:, :, cc].mean(axis=(1, 2)) for r in rows for cc in cols], axis=1)
    return np.concatenate([binned.reshape(n, -1), layout], axis=1)


def tactile_fd(
    real: np.ndarray,
    fake: np.ndarray,
    *,
    time_bins: int = 8,
    grid: int = 4,
    standardize: bool = True,
    min_scale: float = 1e-2,
) -> float:
    """Frechet distance between real and generated tactile sequences on :func:`tactile_features`.

    With ``standardize`` (default) every feature is centred and divided by its standard
    deviation over the *real* set (floored at ``min_scale``, on the [0, 1] intensity scale, so a
    feature that is constant in the real data cannot blow up), so the distance is in units of
    the real data's spread and a fixed real set gives one scale for every model compared to it.

    Limits: the descriptors are hand-made statistics, not learned features: they see intensity,
    contrast, edges, the amount, place and motion of deformation and its temporal profile, but
    not fine texture, object identity or individual marker tracks (marker displacement enters
    only through the deviation maps and their centroid). Values depend on the sensor and its
    rendering, so compare models on the same sensor and the same real set only, never across
    sensors; like every Frechet distance it is biased upward for small sets (compare at equal
    set sizes). Needs no downloaded weights and runs on numpy alone.
    """
    f_real = tactile_features(real, time_bins, grid)
    f_fake = tactile_features(fake, time_bins, grid)
    if f_real.shape[1] != f_fake.shape[1]:
        raise ValueError(f"real and fake sequences give different feature sizes "
                         f"({f_real.shape[1]} vs {f_fake.shape[1]})")
    if standardize:
        center = f_real.mean(axis=0)
        scale = np.maximum(f_real.std(axis=0, ddof=1) if f_real.shape[0] > 1 else 0.0, min_scale)
        f_real, f_fake = (f_real - center) / scale, (f_fake - center) / scale
    return frechet_distance_from_features(f_real, f_fake)

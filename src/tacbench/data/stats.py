"""Normalisation statistics: per-episode moments, exact aggregation, and a normaliser.

Statistics are reduced over frames and, for images, over pixels: a 1-D feature (D,) gets D
values per statistic; an (H, W, C) image gets C (per channel); an (H, W) map and a scalar get
one. Per-episode statistics are stored with each episode, so the statistics of any subset of
episodes (a training split, successes only) are aggregated without reading frames again.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

STAT_NAMES = ("min", "max", "mean", "std", "count")


def _as_rows(arr: np.ndarray) -> np.ndarray:
    """(T, ...) -> (N, D) rows over which statistics are reduced (see module docstring)."""
    arr = np.asarray(arr)
    if arr.ndim == 1:  # scalars per frame
        return arr.reshape(-1, 1)
    if arr.ndim == 2:  # (T, D)
        return arr
    if arr.ndim == 4:  # (T, H, W, C) images: per channel
        return arr.reshape(-1, arr.shape[-1])
    return arr.reshape(-1, 1)  # (T, H, W) maps and higher: one statistic


def episode_stats(arr: np.ndarray) -> dict[str, list]:
    """{"count", "mean", "m2" (sum of squared deviations), "min", "max"} of one episode's
    (T, ...) array; exact for uint8 images (from histograms)."""
    arr = np.asarray(arr)
    if arr.dtype == np.bool_:
        arr = arr.astype(np.uint8)
    rows = _as_rows(arr)
    n, d = rows.shape
    if n == 0:
        z = [0.0] * d
        return {"count": 0, "mean": z, "m2": z, "min": z, "max": z}
    if rows.dtype == np.uint8:
        means, m2s, mins, maxs = [], [], [], []
        values = np.arange(256, dtype=np.float64)
        for c in range(d):
            hist = np.bincount(rows[:, c], minlength=256).astype(np.float64)
            mean = float(hist @ values / n)
            means.append(mean)
            m2s.append(float(hist @ (values - mean) ** 2))
            nz = np.flatnonzero(hist)
            mins.append(float(nz[0]))
            maxs.append(float(nz[-1]))
        return {"count": int(n), "mean": means, "m2": m2s, "min": mins, "max": maxs}
    x = rows.astype(np.float64)
    mean = x.mean(axis=0)
    return {
        "count": int(n),
        "mean": mean.tolist(),
        "m2": ((x - mean) ** 2).sum(axis=0).tolist(),
        "min": x.min(axis=0).tolist(),
        "max": x.max(axis=0).tolist(),
    }


def aggregate(per_episode: Sequence[Mapping[str, Mapping[str, Any]]]) -> dict[str, dict[str, list]]:
    """Combine per-episode statistics {key: episode_stats} into {key: {min, max, mean, std,
    count}} (Chan et al.'s parallel variance; population std)."""
    out: dict[str, dict[str, list]] = {}
    if not per_episode:
        return out
    for key in per_episode[0]:
        n, mean, m2, lo, hi = 0, None, None, None, None
        for ep in per_episode:
            s = ep[key]
            nb = s["count"]
            if nb == 0:
                continue
            mb, m2b = np.asarray(s["mean"]), np.asarray(s["m2"])
            if mean is None:
                n, mean, m2 = nb, mb, m2b
                lo, hi = np.asarray(s["min"]), np.asarray(s["max"])
                continue
            delta = mb - mean
            tot = n + nb
            mean = mean + delta * nb / tot
            m2 = m2 + m2b + delta**2 * n * nb / tot
            n = tot
            lo, hi = np.minimum(lo, s["min"]), np.maximum(hi, s["max"])
        if mean is None:
            continue
        out[key] = {"min": lo.tolist(), "max": hi.tolist(), "mean": mean.tolist(),
                    "std": np.sqrt(m2 / n).tolist(), "count": int(n)}
    return out


@dataclass(frozen=True)
class Normalizer:
    """Per-key affine normalisation from dataset statistics.

    ``mode="minmax"`` maps [min, max] to [-1, 1]; ``mode="meanstd"`` subtracts the mean and
    divides by the standard deviation. A dimension with (almost) no spread in the data (spread
    at most ``eps``, e.g. roll and pitch in every stack_cube demonstration) normalises to 0 and
    *unnormalises to its constant* whatever the input: a model's output for it is ignored, so a
    network error there can never reach the robot (see :meth:`constant`).
    Works on numpy arrays and torch tensors whose last axis is the feature axis (use
    ``channel_axis=-3`` for channel-first images).

    Attributes:
        stats: {key: {"min", "max", "mean", "std", "count"}} (lists).
        mode: "minmax" or "meanstd".
        eps: spread below which a dimension is not scaled.
    """

    stats: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    mode: str = "minmax"
    eps: float = 1e-6

    def __post_init__(self) -> None:
        if self.mode not in ("minmax", "meanstd"):
            raise ValueError(f"Normalizer mode must be 'minmax' or 'meanstd', got {self.mode!r}")

    def scale_offset(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(scale, offset) with normalized = x * scale + offset, float32 arrays."""
        if key not in self.stats:
            raise KeyError(f"no normalisation statistics for {key!r}; have {sorted(self.stats)}")
        s = self.stats[key]
        if self.mode == "minmax":
            lo, hi = np.asarray(s["min"], np.float64), np.asarray(s["max"], np.float64)
            span = hi - lo
            ok = span > self.eps
            scale = np.where(ok, 2.0 / np.where(ok, span, 1.0), 1.0)
            offset = np.where(ok, -1.0 - lo * scale, -lo)
        else:
            mean, std = np.asarray(s["mean"], np.float64), np.asarray(s["std"], np.float64)
            ok = std > self.eps
            scale = np.where(ok, 1.0 / np.where(ok, std, 1.0), 1.0)
            offset = -mean * scale
        return scale.astype(np.float32), offset.astype(np.float32)

    def constant(self, key: str) -> tuple[np.ndarray, np.ndarray]:
        """(mask, value): which dimensions of ``key`` are constant in the data (no spread above
        ``eps``), and their constant (the minimum for ``minmax``, the mean for ``meanstd``)."""
        if key not in self.stats:
            raise KeyError(f"no normalisation statistics for {key!r}; have {sorted(self.stats)}")
        s = self.stats[key]
        if self.mode == "minmax":
            lo, hi = np.asarray(s["min"], np.float64), np.asarray(s["max"], np.float64)
            return ~(hi - lo > self.eps), lo.astype(np.float32)
        return ~(np.asarray(s["std"], np.float64) > self.eps), np.asarray(s["mean"], np.float32)

    def _params(self, key: str, x, channel_axis: int):
        scale, offset = self.scale_offset(key)
        if channel_axis != -1:
            shape = (-1,) + (1,) * (-channel_axis - 1)
            scale, offset = scale.reshape(shape), offset.reshape(shape)
        if not isinstance(x, np.ndarray):  # torch tensor
            import torch

            scale = torch.as_tensor(scale, device=x.device)
            offset = torch.as_tensor(offset, device=x.device)
        return scale, offset

    def normalize(self, key: str, x, channel_axis: int = -1):
        scale, offset = self._params(key, x, channel_axis)
        return x * scale + offset

    def unnormalize(self, key: str, y, channel_axis: int = -1):
        """Inverse of :meth:`normalize`; constant dimensions decode to their constant."""
        scale, offset = self._params(key, y, channel_axis)
        x = (y - offset) / scale
        mask, value = self.constant(key)
        if not mask.any():
            return x
        if channel_axis != -1:
            shape = (-1,) + (1,) * (-channel_axis - 1)
            mask, value = mask.reshape(shape), value.reshape(shape)
        if isinstance(y, np.ndarray):
            return np.where(mask, value.astype(x.dtype), x)
        import torch

        return torch.where(torch.as_tensor(mask, device=y.device), torch.as_tensor(value, device=y.device,
                                                                                  dtype=x.dtype), x)

    def to_dict(self) -> dict[str, Any]:
        return {"mode": self.mode, "eps": self.eps, "stats": {k: dict(v) for k, v in self.stats.items()}}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Normalizer:
        return cls(stats=dict(d["stats"]), mode=d["mode"], eps=float(d.get("eps", 1e-6)))

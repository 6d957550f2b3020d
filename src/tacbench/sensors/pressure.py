"""FlexiTac pressure map: depth at the native grid -> taxel readings.

Model (approximations stated): each taxel is a spring of stiffness ``stiffness_n_per_m`` on a
Winkler bed (no coupling), loaded by the mean indentation over its area (block average of the
native grid): ``f = k * mean(d)``. When the simulator's total contact normal force on the pad
is given (``normal_force``, as :class:`~tacbench.sensors.contact.TouchReader` returns it), the
Winkler field only sets the distribution and is rescaled to that total, so the readings agree
with the force the physics applies whatever the contact softness. Then a cross-talk blur that
conserves the total (Gaussian, ``crosstalk_sigma_taxels``), a hard saturation at
``saturation_n`` per taxel, a no-load ``baseline`` and Gaussian noise (``noise_std``, fraction
of full scale), all as a fraction of full scale in [0, 1]; raw counts are that times 255.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .spec import SensorSpec


@lru_cache(maxsize=32)
def _blur_matrix(n: int, sigma: float) -> np.ndarray:
    """(n, n) Gaussian blur with mirrored edges: symmetric, rows and columns sum to 1, so it
    keeps a uniform load uniform and conserves the total."""
    if sigma <= 0:
        return np.eye(n)
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    m = np.zeros((n, n))
    for i in range(n):
        for off, wgt in zip(range(-r, r + 1), k):
            j = i + off
            while j < 0 or j >= n:           # symmetric reflection: -1 -> 0, n -> n - 1
                j = -1 - j if j < 0 else 2 * n - 1 - j
            m[i, j] += wgt
    return m


def taxel_forces(spec: SensorSpec, depth: np.ndarray, normal_force: np.ndarray | None = None) -> np.ndarray:
    """(N, R, C) float64 taxel forces in N before cross-talk, saturation and noise.

    depth: (N, h, w) metres at ``spec.depth_shape``; normal_force: (N,) N or None.
    """
    depth = np.asarray(depth, dtype=np.float64)
    r, c = spec.image_shape
    h, w = spec.depth_shape
    if depth.ndim != 3 or depth.shape[1:] != (h, w):
        raise ValueError(f"depth must be (N, {h}, {w}), got {depth.shape}")
    n = depth.shape[0]
    d = np.clip(depth, 0.0, spec.max_depth_mm * 1e-3)
    mean = d.reshape(n, r, h // r, c, w // c).mean(axis=(2, 4))
    f = spec.stiffness_n_per_m * mean
    if normal_force is not None:
        normal_force = np.asarray(normal_force, dtype=np.float64).reshape(n)
        total = f.sum(axis=(1, 2))
        scale = np.divide(normal_force, total, out=np.zeros(n), where=total > 0)
        f = f * scale[:, None, None]
    return f


def render_pressure(spec: SensorSpec, depth: np.ndarray, rng: np.random.Generator | None = None,
                    normal_force: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """FlexiTac readings.

    Args:
        spec: a pressure :class:`SensorSpec`.
        depth: (N, h, w) indentation at ``spec.depth_shape``, metres.
        rng: noise source; None renders without noise.
        normal_force: (N,) total contact normal force per pad, N, or None (Winkler magnitude).

    Returns:
        (normalised (N, R, C) float32 in [0, 1], raw (N, R, C) uint8 counts).
    """
    if spec.kind != "pressure":
        raise ValueError(f"sensor {spec.name!r} is not a pressure sensor")
    f = taxel_forces(spec, depth, normal_force)
    r, c = spec.image_shape
    f = _blur_matrix(r, spec.crosstalk_sigma_taxels) @ f @ _blur_matrix(c, spec.crosstalk_sigma_taxels).T
    level = spec.baseline + (1.0 - spec.baseline) * np.minimum(f, spec.saturation_n) / spec.saturation_n
    if rng is not None and spec.noise_std > 0:
        level = level + spec.noise_std * rng.standard_normal(level.shape)
    norm = np.clip(level, 0.0, 1.0).astype(np.float32)
    raw = np.rint(norm * np.float32(255.0)).astype(np.uint8)
    return norm, raw


def pressure_to_force(spec: SensorSpec, normalised: np.ndarray) -> np.ndarray:
    """Invert the readout (no noise): (N, R, C) normalised -> taxel forces in N (saturated
    taxels read ``saturation_n``)."""
    return (np.asarray(normalised, np.float64) - spec.baseline) / (1.0 - spec.baseline) * spec.saturation_n

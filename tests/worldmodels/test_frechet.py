"""Frechet distance (closed forms) and the tactile FD: numpy only (the I3D network and FVD: test_i3d.py)."""

from __future__ import annotations

import numpy as np
import pytest

from tacbench.worldmodels.frechet import (
    feature_statistics,
    frechet_distance,
    frechet_distance_from_features,
    tactile_fd,
    tactile_features,
    trace_sqrt_product,
)

# ---------------------------------------------------------------- Frechet distance, closed forms


def _random_spd(rng, d, rank=None):
    a = rng.normal(size=(d, rank or d))
    return a @ a.T + (0.0 if rank else 0.1 * np.eye(d))


def test_diagonal_covariances_match_the_analytic_formula():
    rng = np.random.default_rng(0)
    d = 7
    mu1, mu2 = rng.normal(size=d), rng.normal(size=d)
    a, b = rng.uniform(0.1, 3.0, size=d), rng.uniform(0.1, 3.0, size=d)
    expected = np.sum((mu1 - mu2) ** 2) + np.sum((np.sqrt(a) - np.sqrt(b)) ** 2)
    got = frechet_distance(mu1, np.diag(a), mu2, np.diag(b))
    assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)
    # one dimension: (m1 - m2)^2 + (s1 - s2)^2
    assert frechet_distance([1.0], [[4.0]], [-2.0], [[9.0]]) == pytest.approx(9.0 + 1.0)


def test_non_commuting_pair_matches_a_direct_square_root_of_s1_s2():
    rng = np.random.default_rng(1)
    d = 6
    s1, s2 = _random_spd(rng, d), _random_spd(rng, d)
    assert np.abs(s1 @ s2 - s2 @ s1).max() > 1e-1  # really non-commuting
    # Direct route: S1 S2 is diagonalisable with positive real eigenvalues; build its square root.
    vals, vecs = np.linalg.eig(s1 @ s2)
    assert np.abs(vals.imag).max() < 1e-9 and vals.real.min() > 0
    root = (vecs * np.sqrt(vals.real)) @ np.linalg.inv(vecs)
    np.testing.assert_allclose((root @ root).real, s1 @ s2, rtol=1e-8, atol=1e-8)
    mu1, mu2 = rng.normal(size=d), rng.normal(size=d)
    expected = np.sum((mu1 - mu2) ** 2) + np.trace(s1) + np.trace(s2) - 2.0 * np.trace(root).real
    assert frechet_distance(mu1, s1, mu2, s2) == pytest.approx(expected, rel=1e-9)
    assert trace_sqrt_product(s1, s2) == pytest.approx(np.trace(root).real, rel=1e-10)
    # symmetric in its two arguments
    assert frechet_distance(mu2, s2, mu1, s1) == pytest.approx(expected, rel=1e-9)


def test_singular_covariances_from_few_samples():
    rng = np.random.default_rng(2)
    f1 = rng.normal(size=(5, 40))  # 5 samples in 40 dimensions: rank-4 covariances
    f2 = rng.normal(loc=0.5, size=(6, 40))
    assert frechet_distance_from_features(f1, f1) == pytest.approx(0.0, abs=1e-9)
    d12, d21 = frechet_distance_from_features(f1, f2), frechet_distance_from_features(f2, f1)
    assert d12 > 1.0 and d12 == pytest.approx(d21, rel=1e-7)
    # against the direct route on the same singular pair
    mu1, s1 = feature_statistics(f1)
    mu2, s2 = feature_statistics(f2)
    vals = np.linalg.eigvals(s1 @ s2)
    direct = np.sum((mu1 - mu2) ** 2) + np.trace(s1) + np.trace(s2) - 2 * np.sqrt(np.clip(vals.real, 0, None)).sum()
    assert d12 == pytest.approx(direct, rel=1e-6)


def test_frechet_input_errors():
    with pytest.raises(ValueError, match="shapes"):
        frechet_distance(np.zeros(3), np.eye(3), np.zeros(2), np.eye(2))
    with pytest.raises(ValueError, match="at least 2"):
        feature_statistics(np.zeros((1, 4)))
    with pytest.raises(ValueError, match="NaN"):
        feature_statistics(np.array([[0.0, np.nan], [1.0, 2.0]]))


# ---------------------------------------------------------------- tactile Frechet distance


def _pressing(n, t=24, size=16, seed=0, shift=0.0, channels=None):
    """Synthetic FlexiTac-like sequences: a Gaussian blob pressed in and released."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size] / (size - 1)
    out = np.empty((n, t, size, size), np.float64)
    profile = np.sin(np.pi * np.arange(t) / (t - 1))
    for i in range(n):
        cx, cy = rng.uniform(0.3, 0.7, size=2) + shift
        width, depth = rng.uniform(0.08, 0.15), rng.uniform(0.5, 0.9)
        blob = np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * width**2))
        out[i] = 0.05 + depth * profile[:, None, None] * blob[None]
    out = np.clip(out + rng.normal(scale=0.01, size=out.shape), 0, 1)
    if channels:
        out = np.repeat(out[..., None], channels, axis=-1) * np.array([1.0, 0.8, 0.6][:channels])
        return (255 * out).astype(np.uint8)
    return out


def test_tactile_features_shapes_and_meaning():
    seq = _pressing(3, channels=None)
    feats = tactile_features(seq)
    assert feats.shape == (3, 8 * (2 * 1 + 7) + 16)
    rgb = _pressing(3, size=32, channels=3)
    assert tactile_features(rgb).shape == (3, 8 * (2 * 3 + 7) + 16)
    # per-frame order: mean, std, |dx|, |dy|, dev mean, dev std, centroid x, centroid y, motion
    right = _pressing(2, shift=0.25)  # blobs in the lower-right quadrant
    per_bin = tactile_features(right)[:, : 8 * 9].reshape(2, 8, 9)
    assert np.all(per_bin[:, 3:5, 6] > 0.1) and np.all(per_bin[:, 3:5, 7] > 0.1)
    left = tactile_features(_pressing(2, shift=-0.25))[:, : 8 * 9].reshape(2, 8, 9)
    assert np.all(left[:, 3:5, 6] < -0.1) and np.all(left[:, 3:5, 7] < -0.1)
    assert np.all(per_bin[:, 3:5, 4] > per_bin[:, :1, 4] + 0.01)  # deformation peaks mid-sequence
    with pytest.raises(ValueError, match="time_bins"):
        tactile_features(seq[:, :5])
    with pytest.raises(TypeError):
        tactile_features(seq.astype(np.int32))


def test_tactile_fd_separates_distributions():
    real = _pressing(200, seed=0)
    same = _pressing(200, seed=1)  # same process, other samples
    shifted = _pressing(200, seed=2, shift=0.15)  # contacts in another place
    static = _pressing(200, seed=3)
    static[:] = static[:, 12:13]  # a frozen frame: no press/release dynamics
    assert tactile_fd(real, real) == pytest.approx(0.0, abs=1e-8)
    d_same, d_shift, d_static = tactile_fd(real, same), tactile_fd(real, shifted), tactile_fd(real, static)
    assert d_same < 0.5 * d_shift and d_same < 0.5 * d_static, (d_same, d_shift, d_static)
    # different lengths are fine (features are binned in time); uint8 RGB works too
    assert np.isfinite(tactile_fd(real, _pressing(50, t=40, seed=4)))
    rgb_real, rgb_fake = _pressing(40, size=24, channels=3), _pressing(40, size=24, channels=3, seed=5, shift=0.15)
    assert tactile_fd(rgb_real, rgb_fake) > tactile_fd(rgb_real, _pressing(40, size=24, channels=3, seed=6))

"""Domain randomisation of the optical image (tacbench.sensors.variation.OpticalVariation)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tacbench.sensors import (
    OpticalVariation,
    VariationRanges,
    get_sensor,
    marker_positions,
    optical,
    pad_grid,
    reference_image,
    render_optical,
    sample_variation,
)
from tacbench.sensors.optical import MARKER_RGB, optical_model, to_uint8

OPTICAL = ["gelsight_r15", "gelsight_mini"]
FULL = OpticalVariation(light_gain=(1.1, 0.9, 1.05), marker_offset_px=(2.5, -1.25),
                        marker_rotation_rad=0.03, noise_std=3.0)


def _sphere(spec, d=0.8e-3, r=5e-3, x=1e-3, y=-0.5e-3):
    X, Y = pad_grid(spec)
    return np.maximum(np.sqrt(np.maximum(r * r - (X - x) ** 2 - (Y - y) ** 2, 0)) - (r - d), 0)


def _presses(spec, n=3):
    return np.stack([_sphere(spec, 0.3e-3 + 0.4e-3 * k, x=(k - 1) * 3e-3) for k in range(n)])


def _centroids(spec, img, centres):
    """(M, 2) darkness-weighted centroids (col, row) of the markers near ``centres``."""
    m = optical_model(spec)
    alpha = np.clip(((m.background - img.astype(np.float32)) / (m.background - MARKER_RGB)).mean(-1), 0, 1)
    half = m.patch
    out = []
    for cx, cy in centres:
        c0, r0 = max(int(cx) - half, 0), max(int(cy) - half, 0)
        win = alpha[r0:int(cy) + half, c0:int(cx) + half]
        rr, cc = np.mgrid[r0:r0 + win.shape[0], c0:c0 + win.shape[1]]
        out.append([(win * (cc + 0.5)).sum() / win.sum(), (win * (rr + 0.5)).sum() / win.sum()])
    return np.array(out)


def _inner(m, pts, margin=0.15):
    return ((pts[:, 0] > margin * m.W) & (pts[:, 0] < (1 - margin) * m.W)
            & (pts[:, 1] > margin * m.H) & (pts[:, 1] < (1 - margin) * m.H))


@pytest.mark.parametrize("name", OPTICAL)
def test_identity_variation_is_the_plain_render_bit_for_bit(name):
    spec = get_sensor(name)
    depth = _presses(spec)
    depth[0] = 0
    shear = np.zeros(depth.shape + (2,))
    shear[depth > 0] = (1e-4, -5e-5)
    plain = render_optical(spec, depth, shear, np.random.default_rng(2))
    for v in (OpticalVariation(), [OpticalVariation()] * 3, OpticalVariation(noise_std=spec.noise_std)):
        assert (render_optical(spec, depth, shear, np.random.default_rng(2), variation=v) == plain).all()
    assert (reference_image(spec, OpticalVariation()) == reference_image(spec)).all()


@pytest.mark.parametrize("name", OPTICAL)
@pytest.mark.parametrize("variation", [FULL, OpticalVariation(light_gain=0.8),
                                       OpticalVariation(marker_offset_px=(-3.0, 4.0)),
                                       OpticalVariation(marker_rotation_rad=-0.05)])
def test_reference_under_a_variation_is_the_zero_depth_render(name, variation):
    spec = get_sensor(name)
    h, w = spec.depth_shape
    ref = reference_image(spec, variation)
    assert ref.shape == (240, 320, 3) and ref.dtype == np.uint8
    zeros = np.zeros((2, h, w))
    assert (render_optical(spec, zeros, np.zeros((2, h, w, 2)), None, variation) == ref).all()
    # the contact code path with zero depth gives it too
    model = optical_model(spec)
    assert (to_uint8(optical._render_contact(model, np.zeros((1, h, w), np.float32), None, variation))[0] == ref).all()
    # and it differs from the plain reference
    assert (ref != reference_image(spec)).any()


def test_light_gain_scales_every_channel_before_rounding():
    spec = get_sensor("gelsight_mini")
    m = optical_model(spec)
    for gain in (0.7, (1.2, 1.0, 0.8)):
        v = OpticalVariation(light_gain=gain)
        g = np.broadcast_to(np.asarray(gain, np.float32), (3,))
        assert (reference_image(spec, v) == to_uint8(m.reference_float * g)).all()
        depth = _sphere(spec)[None]
        plain = optical._render_contact(m, depth.astype(np.float32), None)
        assert (render_optical(spec, depth, None, None, v) == to_uint8(plain * g)).all()


@pytest.mark.parametrize("name", OPTICAL)
def test_marker_grid_moves_by_the_offset_and_rotation(name):
    spec = get_sensor(name)
    m = optical_model(spec)
    v = OpticalVariation(marker_offset_px=(3.0, -2.0), marker_rotation_rad=0.04)
    pts = marker_positions(m, v)
    assert pts.shape == m.markers_px.shape and pts.dtype == np.float32
    c = np.array([m.W / 2, m.H / 2])
    q, p = m.markers_px - c, pts - c - (3.0, -2.0)
    np.testing.assert_allclose(np.hypot(*p.T), np.hypot(*q.T), atol=1e-3)          # a rotation
    ang = np.arctan2(p[:, 1], p[:, 0]) - np.arctan2(q[:, 1], q[:, 0])
    far = np.hypot(*q.T) > 20
    np.testing.assert_allclose(np.angle(np.exp(1j * ang[far])), 0.04, atol=1e-4)    # +x towards +y
    np.testing.assert_array_equal(marker_positions(spec, v), pts)
    assert (marker_positions(m) == m.markers_px).all()
    # the image draws them there
    inner = _inner(m, pts)
    found = _centroids(spec, reference_image(spec, v), pts[inner])
    np.testing.assert_allclose(found, pts[inner], atol=0.05)


@pytest.mark.parametrize("name", OPTICAL)
def test_shear_moves_the_moved_markers_by_the_same_amount(name):
    spec = get_sensor(name)
    m = optical_model(spec)
    h, w = spec.depth_shape
    v = OpticalVariation(marker_offset_px=(4.0, 3.0), marker_rotation_rad=-0.03)
    shear = np.zeros((1, h, w, 2))
    shear[..., 0] = 0.15e-3
    pts = marker_positions(m, v)
    inner = _inner(m, pts, 0.25)
    img = render_optical(spec, np.zeros((1, h, w)), shear, None, v)[0]
    moved = _centroids(spec, img, pts[inner]) - _centroids(spec, reference_image(spec, v), pts[inner])
    np.testing.assert_allclose(moved[:, 0], 0.15 / spec.mm_per_px, rtol=0.1)
    np.testing.assert_allclose(moved[:, 1], 0.0, atol=0.1)


@pytest.mark.parametrize("shape", [(60, 80), (240, 320)])
def test_marker_displacement_is_sampled_at_the_moved_grid(shape):
    """Against the full-grid field interpolated bilinearly at the moved centres (a large
    offset pushes some markers onto the grid's last rows and columns)."""
    spec = dataclasses.replace(get_sensor("gelsight_mini"), depth_shape=shape)
    m = optical_model(spec)
    h, w = shape
    depth = np.stack([_sphere(spec, 1.2e-3, r=8e-3, x=8e-3, y=5e-3), _sphere(spec, 0.6e-3, x=-4e-3)])
    rng = np.random.default_rng(0)
    shear = (rng.normal(0, 1e-4, depth.shape + (2,)) + 5e-5).astype(np.float32)
    d = np.minimum(depth.astype(np.float32), m.max_depth)
    smooth = m.gy @ d @ m.gxT
    ux = -m.bulge * optical._gradient(smooth, m.pitch_x, 2) + m.gy @ shear[..., 0] @ m.gxT
    uy = -m.bulge * optical._gradient(smooth, m.pitch_y, 1) + m.gy @ shear[..., 1] @ m.gxT
    vs = [OpticalVariation(marker_offset_px=(30.0, 25.0)), OpticalVariation(marker_rotation_rad=0.1)]
    got = optical.marker_displacement(m, d, smooth, shear, variation=vs)
    for i, v in enumerate(vs):
        pts = marker_positions(m, v).astype(np.float64)
        nx = np.clip(pts[:, 0] * w / m.W - 0.5, 0, w - 1)
        ny = np.clip(pts[:, 1] * h / m.H - 0.5, 0, h - 1)
        assert i == 1 or (nx.max() == w - 1 and ny.max() == h - 1)
        x0, y0 = np.minimum(np.floor(nx).astype(int), w - 2), np.minimum(np.floor(ny).astype(int), h - 2)
        fx, fy = nx - x0, ny - y0
        expect = []
        for f in (ux[i], uy[i]):
            expect.append((f[y0, x0] * (1 - fx) * (1 - fy) + f[y0, x0 + 1] * fx * (1 - fy)
                           + f[y0 + 1, x0] * (1 - fx) * fy + f[y0 + 1, x0 + 1] * fx * fy) * m.px_per_m)
        expect = np.stack(expect, axis=1)
        np.testing.assert_allclose(got[i], expect, rtol=1e-4, atol=1e-4 * np.abs(expect).max())
    # a single variation applies to every image; None samples the rest grid
    one = optical.marker_displacement(m, d, smooth, shear, variation=vs[0])
    np.testing.assert_allclose(one[0], got[0], rtol=1e-5, atol=1e-6)
    rest = optical.marker_displacement(m, d, smooth, shear)
    assert np.abs(rest - got).max() > 0.1


def test_noise_std_of_the_variation_replaces_the_spec():
    spec = get_sensor("gelsight_r15")
    h, w = spec.depth_shape
    z = np.zeros((2, h, w))
    quiet = render_optical(spec, z, None, np.random.default_rng(1), OpticalVariation(noise_std=0.0))
    assert (quiet == reference_image(spec)).all()
    loud = render_optical(spec, z, None, np.random.default_rng(1), OpticalVariation(noise_std=6.0))
    diff = loud.astype(np.float64) - reference_image(spec)
    assert diff.std() == pytest.approx(np.sqrt(36 + 1 / 12), rel=0.05)
    again = render_optical(spec, z, None, np.random.default_rng(1), OpticalVariation(noise_std=6.0))
    assert (loud == again).all()
    # no rng: no noise whatever the variation says
    assert (render_optical(spec, z, None, None, OpticalVariation(noise_std=6.0)) == reference_image(spec)).all()


def test_one_variation_per_image_equals_rendering_each_alone():
    spec = get_sensor("gelsight_mini")
    depth = _presses(spec)
    depth[1] = 0                                                  # an image without contact
    shear = np.zeros(depth.shape + (2,))
    shear[..., 1] = 4e-5 * (depth > 0)
    rng = np.random.default_rng(5)
    vs = [sample_variation(spec, rng) for _ in range(3)]
    batch = render_optical(spec, depth, shear, None, vs)
    for i, v in enumerate(vs):
        alone = render_optical(spec, depth[i:i + 1], shear[i:i + 1], None, v)[0]
        assert (batch[i] == alone).all()
    assert (batch[1] == reference_image(spec, vs[1])).all()
    with pytest.raises(ValueError, match="2 variations for 3 images"):
        render_optical(spec, depth, shear, None, vs[:2])
    with pytest.raises(TypeError):
        render_optical(spec, depth, shear, None, [vs[0], None, vs[2]])
    with pytest.raises(TypeError):
        reference_image(spec, vs)


def test_sample_variation_is_seeded_within_ranges_and_draws_seven_numbers():
    spec = get_sensor("gelsight_r15")
    ranges = VariationRanges(light_gain=(0.8, 1.2), marker_offset_px=3.0, marker_rotation_rad=0.05,
                             noise_scale=(0.5, 2.0))
    a = [sample_variation(spec, np.random.default_rng(9), ranges) for _ in range(2)]
    assert a[0] == a[1] and hash(a[0]) == hash(a[1])
    rng = np.random.default_rng(3)
    draws = [sample_variation(spec, rng, ranges) for _ in range(200)]
    gains = np.array([v.light_gain for v in draws])
    assert gains.shape == (200, 3) and gains.min() >= 0.8 and gains.max() <= 1.2 and np.ptp(gains) > 0.3
    off = np.array([v.marker_offset_px for v in draws])
    assert np.abs(off).max() <= 3.0 and np.abs(off).max() > 2.5
    rot = np.array([v.marker_rotation_rad for v in draws])
    assert np.abs(rot).max() <= 0.05 and rot.min() < 0 < rot.max()
    noise = np.array([v.noise_std for v in draws])
    assert noise.min() >= 0.5 * spec.noise_std and noise.max() <= 2.0 * spec.noise_std
    # exactly one rng.random(7) per draw, whatever the ranges
    r1, r2 = np.random.default_rng(4), np.random.default_rng(4)
    sample_variation(spec, r1, VariationRanges(per_channel_gain=False))
    r2.random(7)
    assert r1.random() == r2.random()
    # zero-width ranges switch parts off; one gain for all channels
    off_ranges = VariationRanges(light_gain=(1.0, 1.0), per_channel_gain=False, marker_offset_px=0.0,
                                 marker_rotation_rad=0.0, noise_scale=(1.0, 1.0))
    v = sample_variation(spec, np.random.default_rng(0), off_ranges)
    assert v == OpticalVariation(noise_std=spec.noise_std) and isinstance(v.light_gain, float)
    with pytest.raises(ValueError, match="not optical"):
        sample_variation(get_sensor("flexitac"), rng)


def test_bad_variations_raise():
    for kwargs in ({"light_gain": -1.0}, {"light_gain": (1.0, 1.0)}, {"light_gain": float("nan")},
                   {"marker_offset_px": (1.0,)}, {"marker_rotation_rad": float("inf")}, {"noise_std": -0.5}):
        with pytest.raises(ValueError, match="OpticalVariation"):
            OpticalVariation(**kwargs)
    with pytest.raises(ValueError, match="VariationRanges"):
        VariationRanges(light_gain=(1.2, 0.8))
    with pytest.raises(ValueError, match="VariationRanges"):
        VariationRanges(marker_offset_px=-1.0)
    v = OpticalVariation(light_gain=[1, 2, 3], marker_offset_px=[1, 2])
    assert v.light_gain == (1.0, 2.0, 3.0) and v.marker_offset_px == (1.0, 2.0) and hash(v)


def test_torch_path_supports_the_variation():
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from tacbench.sensors.optical_torch import render_optical_torch

    for name in OPTICAL:
        spec = get_sensor(name)
        depth = _presses(spec)
        depth[-1] = 0
        shear = np.zeros(depth.shape + (2,))
        shear[..., 0] = 5e-5 * (depth > 0)
        vs = [FULL, OpticalVariation(light_gain=0.9), OpticalVariation(marker_offset_px=(-2.0, 1.0))]
        for v in (FULL, vs):
            a = render_optical(spec, depth, shear, None, v)
            b = render_optical_torch(spec, depth, shear, None, variation=v).numpy()
            diff = np.abs(a.astype(int) - b.astype(int))
            assert diff.mean() < 0.05 and (diff > 0).mean() < 0.005 and diff.max() <= 8
        assert (np.abs(b[-1].astype(int) - reference_image(spec, vs[-1])) <= 1).all()
        n1 = render_optical_torch(spec, depth, None, np.random.default_rng(1), variation=FULL).numpy()
        n2 = render_optical_torch(spec, depth, None, np.random.default_rng(1), variation=FULL).numpy()
        assert (n1 == n2).all()
        quiet = render_optical_torch(spec, depth[-1:], None, np.random.default_rng(1),
                                     variation=OpticalVariation(noise_std=0.0)).numpy()
        assert (quiet[0] == reference_image(spec)).all()

import dataclasses

import numpy as np
import pytest

from tacbench.sensors import ShearTracker, get_sensor, pad_grid, reference_image, render_optical
from tacbench.sensors.optical import MARKER_RGB, optical_model
from tacbench.sensors.probe import build_probe_scene

OPTICAL = ["gelsight_r15", "gelsight_mini"]


def _sphere(spec, d, r=0.005, x=0.0, y=0.0):
    X, Y = pad_grid(spec)
    return np.maximum(0.0, np.sqrt(np.maximum(r * r - (X - x) ** 2 - (Y - y) ** 2, 0)) - (r - d))


def _marker_centroids(spec, img):
    """(M, 2) darkness-weighted centroids (col, row) around each rest position."""
    m = optical_model(spec)
    bg = m.background
    alpha = np.clip(((bg - img.astype(np.float32)) / (bg - MARKER_RGB)).mean(-1), 0, 1)
    half = m.patch
    out = []
    for cx, cy in m.markers_px:
        c0, r0 = int(cx) - half, int(cy) - half
        win = alpha[max(r0, 0):r0 + 2 * half, max(c0, 0):c0 + 2 * half]
        rr, cc = np.mgrid[max(r0, 0):max(r0, 0) + win.shape[0], max(c0, 0):max(c0, 0) + win.shape[1]]
        out.append([(win * (cc + 0.5)).sum() / win.sum(), (win * (rr + 0.5)).sum() / win.sum()])
    return np.array(out)


@pytest.mark.parametrize("name", OPTICAL)
def test_no_contact_is_the_reference_image_exactly(name):
    spec = get_sensor(name)
    h, w = spec.depth_shape
    imgs = render_optical(spec, np.zeros((3, h, w)), np.zeros((3, h, w, 2)), None)
    ref = reference_image(spec)
    assert imgs.shape == (3, 240, 320, 3) and imgs.dtype == np.uint8
    assert (imgs == ref).all()
    # the contact code path (forced by a shear that is zero only in effect) gives it too
    model = optical_model(spec)
    from tacbench.sensors.optical import _render_contact, to_uint8
    assert (to_uint8(_render_contact(model, np.zeros((1, h, w), np.float32), None))[0] == ref).all()
    # reference = background + markers: every marker rest centre is dark, the rest background
    bg = np.clip(model.background + 0.5, 0, 255).astype(np.uint8)
    cx, cy = model.markers_px[0].astype(int)
    assert ref[cy, cx].max() < 40 and (ref[0, 0] == bg[0, 0]).all()
    assert len(model.markers_px) == spec.marker_grid[0] * spec.marker_grid[1]


@pytest.mark.parametrize("name", OPTICAL)
def test_image_change_grows_with_depth(name):
    spec = get_sensor(name)
    ref = reference_image(spec).astype(np.int32)
    depth = np.stack([_sphere(spec, d * 1e-3) for d in (0.1, 0.3, 0.6, 1.0, 1.5)])
    imgs = render_optical(spec, depth, None, None).astype(np.int32)
    change = np.abs(imgs - ref).sum(axis=(1, 2, 3))
    area = (np.abs(imgs - ref).max(-1) > 8).sum(axis=(1, 2))
    assert np.all(np.diff(change) > 0) and np.all(np.diff(area) > 0)


@pytest.mark.parametrize("name", OPTICAL)
def test_shear_plus_x_moves_markers_to_higher_columns(name):
    spec = get_sensor(name)
    h, w = spec.depth_shape
    shear = np.zeros((1, h, w, 2))
    shear[..., 0] = 0.15e-3                     # uniform +x gel displacement, no indentation
    img = render_optical(spec, np.zeros((1, h, w)), shear, None)[0]
    moved = _marker_centroids(spec, img) - _marker_centroids(spec, reference_image(spec))
    m = optical_model(spec)
    inner = ((m.markers_px[:, 0] > 0.25 * m.W) & (m.markers_px[:, 0] < 0.75 * m.W)
             & (m.markers_px[:, 1] > 0.25 * m.H) & (m.markers_px[:, 1] < 0.75 * m.H))
    expect = 0.15 / spec.mm_per_px
    np.testing.assert_allclose(moved[inner, 0], expect, rtol=0.1)
    np.testing.assert_allclose(moved[inner, 1], 0.0, atol=0.1)


def test_dragging_a_probe_plus_x_moves_markers_plus_x_end_to_end():
    spec = get_sensor("gelsight_r15")
    scene = build_probe_scene(spec, "peg")
    tracker = ShearTracker(spec, 1)
    for x in np.linspace(0, 0.3e-3, 4):
        reading = scene.place(1.0e-3, x_m=x)
        shear = tracker.update(reading)
    still = scene.place(1.0e-3, x_m=0.3e-3)
    with_shear = render_optical(spec, still.depth, shear, None)[0]
    no_shear = render_optical(spec, still.depth, None, None)[0]
    # compare marker positions in the patch, with and without the tracked shear
    m = optical_model(spec)
    d_img = np.abs(with_shear.astype(int) - no_shear.astype(int)).max(-1)
    cols = np.nonzero(d_img > 30)[1]
    assert cols.size > 0
    dark_shear = (with_shear.max(-1) < 60)
    dark_plain = (no_shear.max(-1) < 60)
    cc = np.arange(m.W)[None, :]
    assert (dark_shear * cc).sum() / dark_shear.sum() > (dark_plain * cc).sum() / dark_plain.sum()


def test_indentation_pushes_markers_outwards():
    spec = get_sensor("gelsight_mini")
    img = render_optical(spec, _sphere(spec, 1.2e-3, r=0.006, x=0.0008)[None], None, None)[0]
    m = optical_model(spec)
    # the marker just right of the contact centre moves right (+x), the one left moves left
    right = np.argmin(np.abs(m.markers_px[:, 0] - (m.W / 2 + 0.0008 / spec.mm_per_px * 1e3 + 35))
                      + np.abs(m.markers_px[:, 1] - m.H / 2))
    left = np.argmin(np.abs(m.markers_px[:, 0] - (m.W / 2 + 0.0008 / spec.mm_per_px * 1e3 - 35))
                     + np.abs(m.markers_px[:, 1] - m.H / 2))
    from tacbench.sensors.optical import marker_displacement
    d = _sphere(spec, 1.2e-3, r=0.006, x=0.0008)[None].astype(np.float32)
    disp = marker_displacement(m, d, m.gy @ d @ m.gxT, None)[0]
    assert disp[right, 0] > 0.5 and disp[left, 0] < -0.5
    assert img.shape == (240, 320, 3)


def test_noise_is_seeded_and_has_the_stated_std():
    spec = get_sensor("gelsight_r15")
    h, w = spec.depth_shape
    z = np.zeros((2, h, w))
    a = render_optical(spec, z, None, np.random.default_rng(7))
    b = render_optical(spec, z, None, np.random.default_rng(7))
    c = render_optical(spec, z, None, np.random.default_rng(8))
    assert (a == b).all() and (a != c).any()
    diff = a.astype(np.float64) - reference_image(spec)
    assert diff.std() == pytest.approx(np.sqrt(spec.noise_std ** 2 + 1 / 12), rel=0.1)


def test_bad_shapes_raise():
    spec = get_sensor("gelsight_mini")
    with pytest.raises(ValueError, match="depth"):
        render_optical(spec, np.zeros((1, 10, 10)), None, None)
    with pytest.raises(ValueError, match="shear"):
        render_optical(spec, np.zeros((1,) + spec.depth_shape), np.zeros((1, 3, 3, 2)), None)


def test_taxim_calibration_loads_when_installed():
    pytest.importorskip("taxim")
    for calib in ("taxim:gelsight", "taxim:gelsight_mini"):
        spec = dataclasses.replace(get_sensor("gelsight_mini"), calibration=calib)
        ref = reference_image(spec)
        img = render_optical(spec, _sphere(spec, 0.8e-3)[None], None, None)[0]
        assert (render_optical(spec, np.zeros((1,) + spec.depth_shape), None, None)[0] == ref).all()
        assert np.abs(img.astype(int) - ref).max() > 20


def test_torch_path_agrees_with_numpy():
    torch = pytest.importorskip("torch")
    torch.set_num_threads(1)
    from tacbench.sensors.optical_torch import render_optical_torch

    rng = np.random.default_rng(3)
    for name in OPTICAL:
        spec = get_sensor(name)
        depth = np.stack([_sphere(spec, rng.uniform(0.2e-3, 1.5e-3), r=0.004, x=rng.uniform(-3e-3, 3e-3),
                                  y=rng.uniform(-2e-3, 2e-3)) for _ in range(4)] + [np.zeros(spec.depth_shape)])
        shear = rng.normal(0, 1e-4, depth.shape + (2,)) * (depth[..., None] > 0)
        a = render_optical(spec, depth, shear, None)
        b = render_optical_torch(spec, depth, shear, None).numpy()
        diff = np.abs(a.astype(int) - b.astype(int))
        assert diff.mean() < 0.05 and (diff > 0).mean() < 0.005 and diff.max() <= 8
        assert (b[-1] == reference_image(spec)).all()
        n1 = render_optical_torch(spec, depth[-1:], None, np.random.default_rng(1)).numpy()
        n2 = render_optical_torch(spec, depth[-1:], None, np.random.default_rng(1)).numpy()
        assert (n1 == n2).all() and (n1 != b[-1:]).any()

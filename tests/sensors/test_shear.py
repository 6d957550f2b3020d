import dataclasses

import numpy as np
import pytest

from tacbench.sensors import ShearTracker, get_sensor
from tacbench.sensors.probe import build_probe_scene

MINI = get_sensor("gelsight_mini")


def _drag(scene, tracker, depth, xs, ys=None):
    ys = np.zeros_like(xs) if ys is None else ys
    for x, y in zip(xs, ys):
        shear = tracker.update(scene.place(depth, x_m=x, y_m=y))
    return shear


def test_drag_plus_x_gives_positive_x_shear_on_the_patch():
    scene = build_probe_scene(MINI, "sphere")
    tracker = ShearTracker(MINI, 1)
    shear = _drag(scene, tracker, 1e-3, np.linspace(0, 0.2e-3, 5))
    depth = scene.place(1e-3, x_m=0.2e-3).depth[0]
    inside = depth > 0.5e-3                   # cap mu * depth = 0.5 mm > 0.2 mm: full stick
    np.testing.assert_allclose(shear[0][inside, 0], 0.2e-3, rtol=1e-6)
    np.testing.assert_allclose(shear[0][inside, 1], 0.0, atol=1e-9)
    assert not shear[0][depth <= 0].any()


def test_shear_is_capped_by_friction_times_depth():
    scene = build_probe_scene(MINI, "sphere")
    tracker = ShearTracker(MINI, 1)
    shear = _drag(scene, tracker, 0.5e-3, np.linspace(0, 2e-3, 21))
    reading = scene.place(0.5e-3, x_m=2e-3)
    mag = np.linalg.norm(shear[0], axis=-1)
    assert np.all(mag <= reading.friction[0] * reading.depth[0] + 1e-12)
    assert mag.max() == pytest.approx(reading.friction[0] * reading.depth[0].max(), rel=1e-6)
    # reversing the drag unloads at once (stick from the slipped state)
    back = tracker.update(scene.place(0.5e-3, x_m=1.9e-3))
    assert back[0][..., 0].max() < shear[0][..., 0].max()


def test_twist_gives_a_swirl():
    scene = build_probe_scene(MINI, "peg")
    tracker = ShearTracker(MINI, 1)
    tracker.update(scene.place(0.5e-3))
    reading = scene.place(0.5e-3)
    a = 0.01
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    reading = dataclasses.replace(reading, obj_rot=rot[None] @ reading.obj_rot)
    u = tracker.update(reading)[0]
    h, w = MINI.depth_shape
    r, c = h // 2, w // 2 + 8                  # a taxel on the +x side of the centre
    assert u[r, c, 1] > 0 and abs(u[r, c, 0]) < 0.1 * u[r, c, 1]


def test_state_round_trip_is_exact_and_reset_clears():
    scene = build_probe_scene(MINI, "sphere")
    tracker = ShearTracker(MINI, 1)
    _drag(scene, tracker, 1e-3, np.linspace(0, 0.1e-3, 3))
    state = tracker.get_state()
    nxt = tracker.update(scene.place(1e-3, x_m=0.15e-3, y_m=0.05e-3))
    tracker.set_state(state)
    again = tracker.update(scene.place(1e-3, x_m=0.15e-3, y_m=0.05e-3))
    np.testing.assert_array_equal(nxt, again)
    tracker.reset()
    assert not tracker.shear.any()
    with pytest.raises(ValueError):
        ShearTracker(MINI, 2).set_state(state)


def test_new_body_or_lift_off_restarts_from_zero():
    scene = build_probe_scene(MINI, "sphere")
    tracker = ShearTracker(MINI, 1)
    _drag(scene, tracker, 1e-3, np.linspace(0, 0.2e-3, 3))
    assert not tracker.update(scene.place(-1e-3)).any()
    assert not tracker.update(scene.place(1e-3, x_m=0.2e-3)).any()   # new onset

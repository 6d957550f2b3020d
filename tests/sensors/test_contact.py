import mujoco
import numpy as np
import pytest

from tacbench.sensors import TouchReader, add_tactile_pad, enable_mesh_touch, get_sensor, pad_grid, touch_warnings
from tacbench.sensors.probe import build_probe_scene

R15 = get_sensor("gelsight_r15")


def test_sphere_depth_is_exact_in_pad_frame():
    scene = build_probe_scene(R15, "sphere")
    r = 0.006
    reading = scene.place(0.8e-3, x_m=0.002, y_m=-0.001)
    X, Y = pad_grid(R15)
    zc = r - 0.8e-3
    expected = np.maximum(0.0, r - np.sqrt((X - 0.002) ** 2 + (Y + 0.001) ** 2 + zc ** 2))
    assert reading.depth.shape == (1,) + R15.depth_shape
    np.testing.assert_allclose(reading.depth[0], expected, atol=1e-7)
    # +x of the pad is increasing column, +y increasing row
    rr, cc = np.unravel_index(np.argmax(reading.depth[0]), R15.depth_shape)
    assert cc > R15.depth_shape[1] / 2 and rr < R15.depth_shape[0] / 2


@pytest.mark.parametrize("sensor", ["gelsight_r15", "gelsight_mini", "flexitac"])
def test_sphere_patch_radius_and_monotonic_area(sensor):
    spec = get_sensor(sensor)
    scene = build_probe_scene(spec, "sphere")
    px, py = spec.depth_pitch_mm
    areas = []
    for d in (0.25, 0.5, 1.0, 1.5):
        depth = scene.place(d * 1e-3).depth[0]
        area = (depth > 0).sum() * px * py
        areas.append(area)
        radius = np.sqrt(area / np.pi)
        assert radius == pytest.approx(np.sqrt(2 * 6.0 * d), rel=0.15)
        assert depth.max() == pytest.approx(d * 1e-3, rel=0.05)
    assert all(b > a for a, b in zip(areas, areas[1:]))


def test_no_contact_reads_zero_and_reports_no_body():
    scene = build_probe_scene(R15, "peg")
    reading = scene.place(-1e-3)  # 1 mm above the gel
    assert not reading.depth.any() and reading.body[0] == -1 and reading.normal_force[0] == 0


def test_sensor_is_skipped_while_stepping_and_read_leaves_physics_unchanged():
    scene = build_probe_scene(R15, "sphere")
    m, d = scene.model, scene.data
    adr = m.sensor_adr[m.sensor(scene.pad.sensor).id]
    n = R15.depth_shape[0] * R15.depth_shape[1]
    scene.place(0.5e-3)
    for _ in range(3):
        mujoco.mj_step(m, d)
    before = d.sensordata[adr:adr + n].copy()
    d.qpos[2] -= 0.5e-3                      # press deeper, then step: sensor must not update
    mujoco.mj_step(m, d)
    np.testing.assert_array_equal(d.sensordata[adr:adr + n], before)
    assert scene.reader.read(m, d).depth.max() > before.max() + 3e-4

    def run(read_every):
        mujoco.mj_resetData(m, d)
        d.qpos[:] = [0.0, 0.0, scene.bottom - 0.3e-3]
        d.ctrl[:] = -2.0
        d.qvel[:] = [0.01, 0.0, 0.0]
        for k in range(60):
            if read_every and k % read_every == 0:
                scene.reader.read(m, d)
            mujoco.mj_step(m, d)
        return d.qpos.copy(), d.qvel.copy()

    q0, v0 = run(0)
    q1, v1 = run(3)
    np.testing.assert_array_equal(q0, q1)
    np.testing.assert_array_equal(v0, v1)


def _two_pad_scene(sensor, gap=0.01, radius=0.0055):
    """Pads facing each other across world y, both with +y (rows) along world -z."""
    spec = mujoco.MjSpec()
    spec.option.gravity = [0, 0, 0]
    pads = []
    for side, sgn in (("left", -1.0), ("right", 1.0)):
        z_axis = np.array([0.0, -sgn, 0.0])          # normal towards the other pad
        y_axis = np.array([0.0, 0.0, -1.0])
        x_axis = np.cross(y_axis, z_axis)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, np.stack([x_axis, y_axis, z_axis], axis=1).ravel())
        body = spec.worldbody.add_body(name=f"{side}_tip", pos=[0, sgn * gap / 2, 0])
        pads.append(add_tactile_pad(spec, body, sensor, side, pos=(0, 0, 0), quat=quat))
    ball = spec.worldbody.add_body(name="ball")
    for i, a in enumerate("xyz"):
        ax = [0.0, 0.0, 0.0]
        ax[i] = 1.0
        ball.add_joint(name=a, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=ax)
    ball.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[radius, 0, 0], mass=0.05)
    model = spec.compile()
    return model, mujoco.MjData(model), pads


def test_left_and_right_pads_are_mirror_consistent():
    model, data, pads = _two_pad_scene(R15)
    reader = TouchReader(model, pads)
    data.qpos[:] = [0.003, 0.0, 0.002]       # offset across (world x) and along the finger (z)
    depth = reader.read(model, data).depth
    assert depth[0].max() > 3e-4
    np.testing.assert_allclose(depth[1], depth[0][:, ::-1], atol=1e-7)
    rows, cols = np.unravel_index(np.argmax(depth[0]), depth[0].shape)
    assert cols > depth.shape[2] / 2          # world +x is the left pad's +x (columns)
    assert rows < depth.shape[1] / 2          # world +z is the pads' -y (rows up)


def test_touch_warnings_flag_meshes_without_sdf():
    spec = mujoco.MjSpec()
    pad = add_tactile_pad(spec, spec.worldbody.add_body(name="tip"), get_sensor("flexitac"), "p")
    mesh = spec.add_mesh(name="blob")
    mesh.make_sphere(subdivision=2)
    body = spec.worldbody.add_body(name="o", pos=[0, 0, 0.01])
    body.add_geom(name="blob_geom", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="blob")
    body.add_geom(name="ball_geom", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.01, 0, 0])
    msgs = touch_warnings(spec.compile(), [pad])
    assert len(msgs) == 1 and "blob_geom" in msgs[0] and "no SDF" in msgs[0]
    assert enable_mesh_touch(spec) == ["blob"]
    assert touch_warnings(spec.compile(), [pad]) == []

import numpy as np
import pytest

from tacbench.sim import PandaConfig, SimConfig, World, new_scene
from tacbench.sim.render import gl_backend


@pytest.fixture(scope="module")
def world():
    cfg = SimConfig()
    spec, names = new_scene(cfg)
    w = World(spec, names, cfg)
    w.reset_robot()
    yield w
    w.close()


def test_home_pose_points_down_over_table(world):
    pos, quat = world.ee_pose()
    assert 0.3 < pos[0] < 0.6 and abs(pos[1]) < 1e-6 and 0.2 < pos[2] < 0.5
    # Hand z axis (approach) points down.
    zaxis = world.data.site_xmat[world.tcp_id].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(zaxis, [0, 0, -1], atol=1e-6)


def test_proprio_layout(world):
    p = world.proprio()
    assert p.shape == (22,) and p.dtype == np.float32
    np.testing.assert_allclose(p[:7], world.q_home, atol=1e-6)
    np.testing.assert_allclose(p[-1], 0.08, atol=1e-6)


def test_pad_frames_are_mirror_images(world):
    d = world.data
    m = world.model
    left, right = (m.site(s).id for s in world.names.pad_sites)
    zl = d.site_xmat[left].reshape(3, 3)[:, 2]
    zr = d.site_xmat[right].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(zl, -zr, atol=1e-9)  # normals face each other
    yl = d.site_xmat[left].reshape(3, 3)[:, 1]
    yr = d.site_xmat[right].reshape(3, 3)[:, 1]
    np.testing.assert_allclose(yl, yr, atol=1e-9)  # both run along the finger
    gap = np.linalg.norm(d.site_xpos[left] - d.site_xpos[right])
    assert gap == pytest.approx(world.gripper_width(), abs=1e-9)


def test_pad_size_follows_config():
    cfg = SimConfig(robot=PandaConfig(pad_size=(0.024, 0.032)))
    spec, names = new_scene(cfg)
    w = World(spec, names, cfg)
    size = w.model.geom(names.pad_geoms[0]).size
    np.testing.assert_allclose(size[:2], [0.012, 0.016])


def test_render_camera(world):
    img = world.render()
    assert img.shape == (224, 224, 3) and img.dtype == np.uint8
    assert img.std() > 5  # not a blank frame
    assert gl_backend() in ("egl", "osmesa", "glfw")


def test_bad_panda_config():
    with pytest.raises(ValueError, match="pad_size"):
        PandaConfig(pad_size=(-0.01, 0.02))
    with pytest.raises(ValueError, match="home_qpos"):
        PandaConfig(home_qpos=(0.0, 0, 0, 0.5, 0, 0, 0))


def test_no_gl_backend_names_packages(monkeypatch):
    import subprocess

    from tacbench.sim import render

    class Failed:
        returncode = 1
        stderr = "ImportError: no display"

    monkeypatch.setattr(render, "_backend", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(subprocess, "run", lambda *a, **k: Failed())
    with pytest.raises(RuntimeError, match="libegl1.*libosmesa6"):
        render.gl_backend()


def test_solve_ik_reaches_pose(world):
    from tacbench.tasks.base import gripper_down_quat

    target_q = gripper_down_quat(0.4)
    assert world.solve_ik([0.55, 0.1, 0.12], target_q)
    pos, quat = world.ee_pose()
    np.testing.assert_allclose(pos, [0.55, 0.1, 0.12], atol=1e-4)
    assert abs(abs(np.dot(quat, target_q)) - 1) < 1e-6
    world.reset_robot()

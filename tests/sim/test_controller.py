import numpy as np
import pytest

from tacbench.sim import SimConfig, World, new_scene
from tacbench.sim import controller as ctl
from tacbench.sim.transforms import quat_conj, quat_mul, quat_to_rotvec


@pytest.fixture()
def world():
    cfg = SimConfig()
    spec, names = new_scene(cfg)
    w = World(spec, names, cfg)
    w.reset_robot()
    return w


def _move(world, action, steps):
    for _ in range(steps):
        world.apply_action(np.asarray(action, dtype=float))
        assert world.step()


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_commanded_5cm_move_reached_within_2mm(world, axis, sign):
    p0, q0 = world.ee_pose()
    a = np.zeros(7)
    a[axis] = sign  # 1 cm per step
    _move(world, a, 5)
    _move(world, np.zeros(7), 6)  # settle for 0.3 s
    p1, q1 = world.ee_pose()
    expected = p0.copy()
    expected[axis] += sign * 0.05
    assert np.linalg.norm(p1 - expected) < 0.002
    assert np.abs(quat_to_rotvec(quat_mul(q1, quat_conj(q0)))).max() < 0.02


def test_zero_action_holds_pose_without_drift(world):
    _move(world, np.zeros(7), 5)
    p0, q0 = world.ee_pose()
    _move(world, np.zeros(7), 100)  # 5 s
    p1, q1 = world.ee_pose()
    assert np.linalg.norm(p1 - p0) < 5e-4
    assert np.linalg.norm(quat_to_rotvec(quat_mul(q1, quat_conj(q0)))) < 5e-3


def test_rotation_command_tracks(world):
    _, q0 = world.ee_pose()
    _move(world, [0, 0, 0, 0, 0, 1.0, -1], 6)  # 0.3 rad about world z
    _move(world, np.zeros(7), 10)
    _, q1 = world.ee_pose()
    rot = quat_to_rotvec(quat_mul(q1, quat_conj(q0)))
    np.testing.assert_allclose(rot, [0, 0, 0.3], atol=0.01)


def test_target_error_is_bounded(world):
    """A blocked motion cannot wind the target up beyond max_error."""
    c = world.cfg.controller
    pos, quat = world.ee_pose()
    tpos, tquat = ctl.update_target(pos + 0.5, quat, pos, quat, np.zeros(3), np.array([0.0, 0.0, 2.0]), c)
    assert np.linalg.norm(tpos - pos) <= c.max_error + 1e-9
    rot = quat_to_rotvec(quat_mul(tquat, quat_conj(quat)))
    assert np.linalg.norm(rot) == pytest.approx(c.max_rot_error)


def test_workspace_clip():
    c = ctl.ControllerConfig()
    q = np.array([0.0, 1.0, 0.0, 0.0])
    pos = np.array([0.84, 0.0, 0.3])
    tpos, tquat = ctl.update_target(pos, q, pos, q, np.array([0.01, 0, 0]), np.zeros(3), c)
    assert tpos[0] == pytest.approx(c.workspace_high[0])
    np.testing.assert_allclose(tquat, q)


def test_posture_torque_is_in_null_space(world):
    import mujoco

    m, d = world.model, world.data
    d.qpos[world.arm_qpos] += 0.2
    mujoco.mj_forward(m, d)
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    mujoco.mj_jacSite(m, d, jacp, jacr, world.tcp_id)
    jac_full = np.vstack([jacp, jacr])
    mass = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, mass)
    minv_jt = np.linalg.solve(mass, jac_full.T)
    c = ctl.ControllerConfig(k_limit=0.0)
    arm = world.arm_dof
    tau = ctl.posture_torque(d.qpos[world.arm_qpos], world.q_home, jac_full[:, arm], minv_jt[arm],
                             world.arm_lower, world.arm_upper, c)
    assert np.linalg.norm(tau) > 1e-3
    # A null-space torque causes no end-effector acceleration: J M^-1 tau = 0 (whole system).
    tau_full = np.zeros(m.nv)
    tau_full[arm] = tau
    raw = np.zeros(m.nv)
    raw[arm] = c.kp_null * (world.q_home - d.qpos[world.arm_qpos])
    leak = np.linalg.norm(jac_full @ np.linalg.solve(mass, tau_full))
    assert leak < 1e-3 * np.linalg.norm(jac_full @ np.linalg.solve(mass, raw))


def test_joint_limit_repulsion_pushes_away():
    c = ctl.ControllerConfig(kp_null=0.0)
    lower, upper = -np.ones(7), np.ones(7)
    q = np.zeros(7)
    q[0] = 0.99  # inside the margin near the upper limit
    tau = ctl.posture_torque(q, np.zeros(7), np.zeros((6, 7)), np.zeros((7, 6)), lower, upper, c)
    assert tau[0] < 0 and np.all(tau[1:] == 0)


def test_config_validation():
    with pytest.raises(ValueError, match="kp_pos"):
        ctl.ControllerConfig(kp_pos=-1.0)
    with pytest.raises(ValueError, match="timestep"):
        SimConfig(timestep=0.0)

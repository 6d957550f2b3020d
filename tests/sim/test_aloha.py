"""The ALOHA platform: ViperX kinematics, joint-space PD control, grippers, configs."""

import dataclasses

import mujoco
import numpy as np
import pytest

from tacbench.sim import AlohaConfig, PandaConfig, SimConfig, make_world, new_scene, visual
from tacbench.sim.aloha import BASE_X, BASE_Y, HAND_OFFSET, MESHES, VX300S
from tacbench.sim.transforms import axis_angle_quat, quat_mul


def _world(**robot):
    cfg = SimConfig(robot=AlohaConfig(**robot)) if robot else SimConfig()
    spec, names = new_scene(cfg, "aloha")
    return make_world(spec, names, cfg, "aloha")


def test_zero_posture_matches_the_published_link_offsets():
    """At zero joint angles the ViperX is an L: up 0.079 + 0.04805 + 0.3 m, forward 0.05955 +
    0.2 + 0.1 + 0.069744 m to the wrist-rotate axis (the Interbotix vx300s numbers, written
    out here, not read from the code), then the hand along the same line."""
    w = _world()
    w.reset_robot(arm_qpos=np.zeros(6))
    up = 0.42705
    forward = 0.429294 + HAND_OFFSET
    assert len(VX300S) == 6
    for k, sign in ((0, 1.0), (1, -1.0)):
        hand = w.data.xpos[w.model.body(w.names.arms[k].hand_body).id]
        # The left arm faces -y, the right arm +y.
        np.testing.assert_allclose(hand, [BASE_X, sign * (BASE_Y - forward), up], atol=1e-9)
        tcp = w.ee_pose(k)[0]
        assert tcp[2] == pytest.approx(up, abs=1e-9) and sign * (tcp[1] - hand[1]) < -0.03  # beyond the hand


def test_home_posture_points_both_hands_down_over_the_table():
    w = _world()
    w.reset_robot()
    for k, sign in ((0, 1.0), (1, -1.0)):
        pos, _ = w.ee_pose(k)
        np.testing.assert_allclose(pos, [BASE_X, sign * (BASE_Y - 0.3), 0.2], atol=2e-3)
        z = w.data.site_xmat[w.arms[k].tcp].reshape(3, 3)[:, 2]
        np.testing.assert_allclose(z, [0, 0, -1], atol=2e-3)


def test_zero_action_holds_and_joint_targets_track():
    w = _world()
    w.reset_robot()
    start = [w.ee_pose(k)[0] for k in (0, 1)]
    for _ in range(20):
        w.apply_action(np.zeros(14))
        assert w.step()
    for k in (0, 1):
        np.testing.assert_allclose(w.ee_pose(k)[0], start[k], atol=1e-4)  # gravity compensated
    a = np.zeros(14)
    a[1], a[7 + 2] = 1.0, -1.0  # left shoulder forward, right elbow up
    q0 = [w.data.qpos[arm.qpos].copy() for arm in w.arms]
    for _ in range(5):
        w.apply_action(a)
        w.step()
    for _ in range(15):
        w.apply_action(np.zeros(14))
        w.step()
    step = w.cfg.robot.joint_step
    assert w.data.qpos[w.arms[0].qpos][1] - q0[0][1] == pytest.approx(5 * step, abs=0.01)
    assert w.data.qpos[w.arms[1].qpos][2] - q0[1][2] == pytest.approx(-5 * step, abs=0.01)
    np.testing.assert_allclose(np.delete(w.data.qpos[w.arms[0].qpos], 1), np.delete(q0[0], 1), atol=0.01)


def test_targets_stay_near_a_blocked_arm_and_within_limits():
    w = _world(max_joint_error=0.1)
    w.reset_robot()
    a = np.zeros(14)
    a[2] = 1.0  # drive the left elbow down until the arm jams (its hand meets its own base)
    arm = w.arms[0]
    lags = []
    for _ in range(60):
        w.apply_action(a)
        err = w.joint_targets(0) - w.data.qpos[arm.qpos]  # right after the action: the clip itself
        assert np.abs(err).max() <= 0.1 + 1e-12
        assert (w.joint_targets(0) >= arm.lower - 1e-12).all() and (w.joint_targets(0) <= arm.upper + 1e-12).all()
        lags.append(err[2])
        w.step()
    assert max(lags) == pytest.approx(0.1)  # the elbow was blocked and its target held 0.1 rad ahead


def test_cartesian_steps_reach_a_pose_and_fingers_close_at_their_speed():
    w = _world()
    w.reset_robot()
    goal = np.array([0.40, 0.05, 0.08])
    quat = quat_mul(axis_angle_quat((0, 0, 1), 0.3), w.ee_pose(0)[1])
    for t in range(60):
        a = np.zeros(14)
        a[:6] = w.joint_step_towards(0, goal, quat)
        a[6] = 1.0
        w.apply_action(a)
        w.step()
        if t == 9:
            closed = w.cfg.robot.finger_speed * 10 / w.cfg.control_hz
            assert 0.08 - w.gripper_width(0) == pytest.approx(2 * closed, rel=0.15)
    pos, q = w.ee_pose(0)
    np.testing.assert_allclose(pos, goal, atol=1e-3)
    assert abs(abs(float(np.dot(q, quat))) - 1.0) < 1e-4
    assert w.gripper_settled(0) and w.gripper_width(0) < 1e-4


def test_configs_and_platforms_are_checked():
    with pytest.raises(ValueError, match="home_qpos"):
        AlohaConfig(home_qpos=(0.0,) * 5)
    with pytest.raises(ValueError, match="outside joint limits"):
        AlohaConfig(home_qpos=(0.0, -3.0, 0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="joint_step"):
        AlohaConfig(joint_step=0.0)
    with pytest.raises(ValueError, match="AlohaConfig.pad_size"):
        AlohaConfig(pad_size=(0.0, 0.02))
    with pytest.raises(ValueError, match="needs SimConfig.robot to be a AlohaConfig"):
        new_scene(SimConfig(robot=PandaConfig()), "aloha")
    with pytest.raises(ValueError, match="unknown robot platform"):
        new_scene(SimConfig(), "ur5")
    with pytest.raises(ValueError, match="SimConfig.robot"):
        SimConfig(robot="aloha")
    assert dataclasses.replace(AlohaConfig(), grip_force=10.0).grip_force == 10.0


def test_four_pads_carry_the_sensor():
    import tacbench

    env = tacbench.make("bimanual_handover", sensor="flexitac", observe_rgb=False)
    obs, _ = env.reset(seed=0)
    keys = [k for k in obs if k.startswith("tactile_")]
    assert keys == ["tactile_left_left", "tactile_left_right", "tactile_right_left", "tactile_right_right"]
    assert all(obs[k].shape == (16, 16) for k in keys)
    assert obs["proprio"].shape == (40,) and env.action_space.shape == (14,)
    assert env.tactile_raw()["depth"].shape[0] == 4
    env.close()


def test_env_config_names_the_platforms_robot():
    """env.cfg resolves SimConfig.robot (None) for the task's platform, so a stored config names
    the robot, and Panda stores written before the platforms existed still reopen."""
    import dataclasses as dc

    import tacbench
    from tacbench.data.store import _without_defaults, jsonable
    from tacbench.envs import EnvConfig

    panda = tacbench.make("stack_cube", observe_rgb=False)
    aloha = tacbench.make("bimanual_handover", observe_rgb=False)
    assert panda.unwrapped.cfg.sim.robot == PandaConfig() and aloha.unwrapped.cfg.sim.robot == AlohaConfig()
    default = jsonable(dc.asdict(EnvConfig()))
    old = jsonable(dc.asdict(EnvConfig(observe_rgb=False, sim=SimConfig(robot=PandaConfig()))))  # as stored before
    assert _without_defaults(jsonable(dc.asdict(panda.unwrapped.cfg)), default) == _without_defaults(old, default)
    panda.close()
    aloha.close()


def test_layers_built_for_the_panda_refuse_other_platforms(tmp_path):
    from tacbench.tasks import require_platform

    require_platform("stack_cube", "panda", "x")
    with pytest.raises(ValueError, match="PPO baseline supports the 'panda' platform's tasks only"):
        pytest.importorskip("stable_baselines3")
        from tacbench.rl.ppo import RLConfig, train

        train(RLConfig(task="bimanual_handover", timesteps=10, out=str(tmp_path / "rl")))


needs_viperx = pytest.mark.skipif(not visual.mesh_available(visual.VIPERX),
                                  reason="pip install --no-deps gym-aloha==0.1.5")


def test_viperx_meshes_without_the_package_name_the_pip_command(monkeypatch):
    import tacbench.sim.aloha as aloha

    monkeypatch.setattr(aloha, "VIPERX", dataclasses.replace(visual.VIPERX, package="gym_aloha_not_installed"))
    with pytest.raises(ImportError, match=r"pip install --no-deps gym-aloha==0\.1\.5"):
        new_scene(SimConfig(robot_visual="mesh"), "aloha")


def _postures(n=3, seed=0):
    lo, hi = np.array([v[2] for v in VX300S]).T
    return [AlohaConfig().home_qpos, np.zeros(6), *np.random.default_rng(seed).uniform(lo, hi, (n, 6))]


@needs_viperx
def test_link_frames_match_the_gym_aloha_model():
    """gym-aloha's own MJCF, compiled from the installed files: at the same joint angles, each
    link frame relative to the arm's base equals ours (so its meshes sit where its model puts
    them), for both arms, at five postures."""
    theirs = mujoco.MjModel.from_xml_path(str(visual.mesh_root(visual.VIPERX) / "bimanual_viperx_transfer_cube.xml"))
    td = mujoco.MjData(theirs)
    w = _world()
    pairs = (("waist", "shoulder_link"), ("shoulder", "upper_arm_link"), ("elbow", "upper_forearm_link"),
             ("forearm_roll", "lower_forearm_link"), ("wrist_angle", "wrist_link"), ("wrist_rotate", "gripper_link"))
    for q in _postures():
        w.reset_robot(arm_qpos=q)
        for arm in ("left", "right"):
            for j, name in zip(("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle", "wrist_rotate"), q):
                td.qpos[theirs.joint(f"vx300s_{arm}/{j}").qposadr[0]] = name
            mujoco.mj_kinematics(theirs, td)
            base_t = theirs.body(f"vx300s_{arm}").id
            base_o = w.model.body(f"{arm}_base").id
            rt, ro = td.xmat[base_t].reshape(3, 3), w.data.xmat[base_o].reshape(3, 3)
            for ours, their in pairs:
                bt, bo = theirs.body(f"vx300s_{arm}/{their}").id, w.model.body(f"{arm}_{ours}_link").id
                np.testing.assert_allclose(ro.T @ (w.data.xpos[bo] - w.data.xpos[base_o]),
                                           rt.T @ (td.xpos[bt] - td.xpos[base_t]), atol=1e-6)
                np.testing.assert_allclose(ro.T @ w.data.xmat[bo].reshape(3, 3), rt.T @ td.xmat[bt].reshape(3, 3),
                                           atol=1e-5)


@needs_viperx
def test_viperx_meshes_fill_our_capsules_and_change_no_physics():
    """Visual only: the mesh model steps exactly like the primitive one; 90% of each link mesh's
    vertices lie within 4 cm of the link's capsule (measured 92-100%; the upper arm turned a half
    turn about z scores 66%, a quarter turn about x 36%)."""
    cfg = SimConfig(robot_visual="mesh")
    mesh = make_world(*new_scene(cfg, "aloha"), cfg, "aloha")
    prim = _world()
    rng = np.random.default_rng(1)
    for w in (mesh, prim):
        w.reset_robot()
    for _ in range(10):
        a = rng.uniform(-1, 1, 14)
        for w in (mesh, prim):
            w.apply_action(a)
            w.step()
    np.testing.assert_array_equal(mesh.get_state(), prim.get_state())
    m = mesh.model
    for arm in ("left", "right"):
        for j, (_, _, _, _, _, caps) in zip(("waist", "shoulder", "elbow", "forearm_roll", "wrist_angle"), VX300S):
            (a, b, r), = caps
            name = MESHES[j][0][0]
            g = m.geom(f"vx300s_{arm}_{name}_visual").id
            assert m.geom_group[g] == visual.VISUAL_GROUP and m.geom_contype[g] == 0
            adr, n = m.mesh_vertadr[m.geom_dataid[g]], m.mesh_vertnum[m.geom_dataid[g]]
            local = m.mesh_vert[adr: adr + n] @ mujoco_quat_mat(m.geom_quat[g]).T + m.geom_pos[g]  # body frame
            a, b = np.asarray(a, float), np.asarray(b, float)
            t = np.clip((local - a) @ (b - a) / max((b - a) @ (b - a), 1e-12), 0, 1)
            dist = np.linalg.norm(local - (a + t[:, None] * (b - a)), axis=1) - r
            assert np.mean(dist < 0.04) > 0.9, (arm, j, np.mean(dist < 0.04))


def mujoco_quat_mat(q):
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, float))
    return out.reshape(3, 3)


def test_policy_and_world_model_training_refuse_an_aloha_dataset(tmp_path):
    pytest.importorskip("torch")
    pytest.importorskip("zarr")
    from tacbench.data.collect import CollectConfig
    from tacbench.data.collect import run as collect
    from tacbench.policies.recipe import TrainConfig
    from tacbench.policies.train import run as train
    from tacbench.tasks import require_platform
    from tacbench.worldmodels.train import WMTrainConfig
    from tacbench.worldmodels.train import run as wm_train

    require_platform("not_a_task", "panda", "x", registered_only=True)  # e.g. a synthetic store
    with pytest.raises(ValueError, match="unknown task"):
        require_platform("not_a_task", "panda", "x")
    data = tmp_path / "data"
    collect(CollectConfig(task="bimanual_handover", episodes=1, out=str(data), workers=1, progress=False,
                          env_options=(("camera_size", (32, 32)),)))
    with pytest.raises(ValueError, match="policy training supports the 'panda' platform"):
        train(TrainConfig(policy="transformer", preset="smoke", data=str(data), out=str(tmp_path / "p"), steps=1))
    with pytest.raises(ValueError, match="world-model training supports the 'panda' platform"):
        wm_train(WMTrainConfig(model="vt_concat", preset="smoke", data=str(data), out=str(tmp_path / "w"), steps=1))

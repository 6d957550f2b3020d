"""Bulb assembly: expert, reward, reset ranges, and the physics of the detent socket."""

import numpy as np
import pytest
from taskutil import assert_socket_and_inhand_in_ranges, run_expert, spearman_with_time

import tacbench
from tacbench.sim.transforms import quat_to_mat
from tacbench.tasks.base import set_free_body


def depth(env):
    return float(-env.task.privileged_state(env.world)["tip_in_socket"][2])


def free_bulb_env(seed=0):
    """An env whose hand has let go and moved 10 cm up, out of the way of the bulb."""
    env = tacbench.make("bulb_assembly", observe_rgb=False)
    env.reset(seed=seed)
    for _ in range(10):
        env.step(np.array([0, 0, 1.0, 0, 0, 0, -1.0]))
    return env


def place_bulb(env, depth_below_mouth):
    """Put the bulb upright on the bore axis with its bottom ``depth_below_mouth`` [m] down."""
    w = env.world
    truth = env.task.privileged_state(w)
    set_free_body(w, w.model.joint("bulb_joint").id, truth["socket_pos"] - np.array([0, 0, depth_below_mouth]),
                  truth["socket_quat"])
    w.forward()


def hold(env, steps, force_z=0.0):
    w = env.world
    bulb = w.model.body("bulb").id
    for _ in range(steps):
        w.data.xfrc_applied[bulb, 2] = force_z
        _, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]))
    w.data.xfrc_applied[bulb] = 0.0
    return info


def test_expert_seats_releases_and_reward_rises():
    env = tacbench.make("bulb_assembly", observe_rgb=False, terminate_on_success=True)
    run = run_expert(env, seed=0)
    info, rewards, deepest = run.info, run.rewards, run.deepest
    assert info["success"] and not info["sim_unstable"]
    assert {"align", "insert", "seat", "release"} <= set(run.phases[1:])
    assert info["insertion_depth"] >= env.task.SUCCESS_DEPTH and not info["plug_in_hand"]
    assert spearman_with_time(rewards) > 0.8
    assert rewards[-1] == 8.0
    # Rigid parts (base, sleeve, detent balls, floor) interpenetrate by less than 0.5 mm; the
    # compliant pads by less than 3 mm.
    assert deepest[0] < 5e-4
    assert deepest[1] < 3e-3


def test_reset_distribution_in_documented_ranges():
    env = tacbench.make("bulb_assembly", observe_rgb=False)
    t = env.task
    m = env.world.model
    robot = {g for g in range(m.ngeom) if m.body(m.geom_bodyid[g]).name.startswith(("panda", "finger", "pad"))}
    others = robot - {m.geom(g).id for g in env.world.names.pad_geoms}
    bulb_geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("bulb").id]
    for seed in range(10):
        env.reset(seed=seed)
        truth = t.privileged_state(env.world)
        inhand = t.get_state()["inhand"]
        assert_socket_and_inhand_in_ranges(t, truth, inhand)
        assert t.INHAND_GAP[0] <= inhand["gap"] <= t.INHAND_GAP[1]
        # The sampled tilt is the bulb's actual tilt from the hand axis (after settling).
        bulb_axis = quat_to_mat(truth["plug_quat"])[:, 2]
        hand_z = env.world.data.site_xmat[env.world.tcp_id].reshape(3, 3)[:, 2]
        tilt = np.arccos(np.clip(-bulb_axis @ hand_z, -1, 1))
        assert abs(tilt - inhand["tilt"]) < 0.01
        # Held by the pads only (the glass is clear of the palm and the fingers' frames).
        pairs = env.world.contact_pairs()
        assert not any((min(a, b), max(a, b)) in pairs for a in bulb_geoms for b in others)
        m_now = t.evaluate(env.world)
        assert m_now["plug_in_hand"] and not m_now["success"] and m_now["insertion_depth"] < -0.02


def test_bulb_does_not_drop_in_under_its_weight():
    """Set on the mouth, upright and on the axis, the bulb stops on the detent balls, and a 5 N
    push does not get it past them."""
    env = free_bulb_env()
    place_bulb(env, -0.001)
    info = hold(env, 40)
    assert 0.0 < depth(env) < env.task.BALL_DEPTH
    assert not info["seated"] and not info["success_now"]
    hold(env, 20, force_z=-5.0)
    assert depth(env) < env.task.BALL_DEPTH


def test_seated_bulb_is_held_by_the_detents():
    """Seated, the detents press the bulb onto the floor and keep it there against a 3 N pull
    (about 8 times its weight); released from the hand, it counts as success."""
    env = free_bulb_env()
    place_bulb(env, env.task.SOCKET_DEPTH)
    info = hold(env, 10)
    assert info["seated"] and info["success_now"]
    info = hold(env, 20, force_z=3.0)
    assert info["seated"]
    assert abs(depth(env) - env.task.SOCKET_DEPTH) < 3e-4


def test_success_needs_the_gripper_to_let_go():
    env = tacbench.make("bulb_assembly", observe_rgb=False)
    env.reset(seed=1)
    for _ in range(env.max_episode_steps):
        if env.task.expert_phase == "release":
            break
        env.step(env.expert_action())
    assert env.task.expert_phase == "release"
    for _ in range(15):  # keep holding the seated bulb instead of opening
        _, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))
        assert info["seated"] and info["plug_in_hand"] and not info["success_now"]


@pytest.mark.slow
def test_expert_without_touch_cannot_correct_the_tilt():
    """Assuming the nominal grasp (what the camera can tell, since the fingers hide the glass),
    the same expert leaves most bulbs jammed or crooked."""
    env = tacbench.make("bulb_assembly", observe_rgb=False, terminate_on_success=True)
    env.task.privileged_inhand = False
    wins = sum(run_expert(env, seed).info["success"] for seed in range(20))
    assert wins <= 6, f"camera-only expert succeeded on {wins}/20"

"""The door family: experts, rewards, reset ranges, and the physics of holding a handle."""

import numpy as np
import pytest

import tacbench
from tacbench.tasks.base import quat_yaw

DOORS = ["sliding_door_open", "pulling_door_open", "hinge_door_open"]


def run(env, seed, track_penetration=False, act=None):
    """Roll out ``act(env)`` (default: the expert). Returns the last info, the rewards, the
    deepest interpenetration [m] of (rigid-rigid contacts, contacts with the finger pads), and
    whether the handle was ever grasped by both pads."""
    env.reset(seed=seed)
    rewards, deepest, info, grasped = [], [0.0, 0.0], {}, False
    pads = [env.world.model.geom(g).id for g in env.world.names.pad_geoms]
    for _ in range(env.max_episode_steps):
        _, r, term, trunc, info = env.step(env.expert_action() if act is None else act(env))
        rewards.append(r)
        grasped = grasped or info["grasped"]
        if track_penetration:
            c = env.world.data.contact
            for g1, g2, dist in zip(c.geom1, c.geom2, c.dist):
                k = int(g1 in pads or g2 in pads)
                deepest[k] = max(deepest[k], float(-dist))
        if term or trunc or info["sim_unstable"]:
            break
    return info, np.array(rewards), deepest, grasped


def spearman_with_time(x):
    ranks = np.argsort(np.argsort(x, kind="stable"), kind="stable")
    return np.corrcoef(ranks, np.arange(len(x)))[0, 1]


@pytest.mark.parametrize("task", DOORS)
def test_expert_opens_and_reward_rises(task):
    env = tacbench.make(task, observe_rgb=False, terminate_on_success=True)
    info, rewards, deepest, _ = run(env, seed=0, track_penetration=True)
    assert info["success"], info
    assert not info["sim_unstable"]
    assert spearman_with_time(rewards) > 0.8
    assert rewards[-1] == 6.0
    assert deepest[0] < 5e-4  # rigid parts: under 0.5 mm
    assert deepest[1] < 3e-3  # the compliant pads: under 3 mm


@pytest.mark.parametrize("task", DOORS)
def test_door_stays_open_after_release(task):
    """The expert lets go and lifts its hand; the joint friction holds the door open."""
    env = tacbench.make(task, observe_rgb=False)
    info, _, _, _ = run(env, seed=1)
    assert env.task.expert_phase == "retreat"
    assert info["success"] and info["success_now"]
    assert info["pads_on_handle"] == 0
    assert info["tcp_to_handle"] > 0.05
    assert abs(env.world.data.qvel[env.task._dof]) < 1e-3


def test_success_needs_hold_time():
    env = tacbench.make("pulling_door_open", observe_rgb=False)
    env.reset(seed=0)
    first_now = first_held = None
    for t in range(env.max_episode_steps):
        _, _, _, _, info = env.step(env.expert_action())
        if info["success_now"] and first_now is None:
            first_now = t
        if info["success"]:
            first_held = t
            break
    assert first_now is not None and first_held - first_now == 10  # t0 ... t0 + 0.5 s at 20 Hz


@pytest.mark.parametrize("task", DOORS)
def test_reset_distribution_in_documented_ranges(task):
    env = tacbench.make(task, observe_rgb=False)
    t = env.task
    m = env.world.model
    seen = []
    for seed in range(10):
        env.reset(seed=seed)
        pos, yaw = t.frame_pose(env.world)
        assert t.FRAME_X[0] <= pos[0] <= t.FRAME_X[1] and t.FRAME_Y[0] <= pos[1] <= t.FRAME_Y[1]
        assert t.FRAME_YAW[0] - 1e-9 <= yaw <= t.FRAME_YAW[1] + 1e-9
        p = t.get_state()["params"]
        assert t.HANDLE_OFFSET[0] <= p["handle_offset"] <= t.HANDLE_OFFSET[1]
        assert t.FRICTIONLOSS[0] <= m.dof_frictionloss[t._dof] <= t.FRICTIONLOSS[1]
        assert t.DAMPING[0] <= m.dof_damping[t._dof] <= t.DAMPING[1]
        assert m.dof_damping[t._dof] == p["damping"] and m.dof_frictionloss[t._dof] == p["frictionloss"]
        metrics = t.evaluate(env.world)
        assert metrics["opening"] == 0.0 and not metrics["success"] and not metrics["grasped"]
        # The hand is meant to approach with its fingers across the handle: the grasp site's
        # yaw is the frame's (knobs) or a quarter turn from it (the sliding door's bar).
        _, site_q = t.grasp_pose(env.world)
        rel = (quat_yaw(site_q) - yaw + np.pi) % (2 * np.pi) - np.pi
        expected = np.pi / 2 if task == "sliding_door_open" else 0.0
        assert abs(rel - expected) < 1e-6
        seen.append(p["handle_offset"])
    assert np.ptp(seen) > 0.3 * (t.HANDLE_OFFSET[1] - t.HANDLE_OFFSET[0])


def test_set_state_restores_episode_parameters():
    env = tacbench.make("hinge_door_open", observe_rgb=False)
    env.reset(seed=5)
    t, m = env.task, env.world.model
    state = env.get_state()
    damping, handle = float(m.dof_damping[t._dof]), m.geom_pos[t._handle].copy()
    site = env.world.data.site_xpos[t._site].copy()
    env.reset(seed=99)
    assert m.dof_damping[t._dof] != damping
    env.set_state(state)
    assert m.dof_damping[t._dof] == damping
    np.testing.assert_array_equal(m.geom_pos[t._handle], handle)
    np.testing.assert_array_equal(env.world.data.site_xpos[t._site], site)


@pytest.mark.parametrize("task", DOORS)
def test_open_gripper_does_not_open_the_door(task):
    """The expert's motions with the gripper never closing: nothing holds the handle."""
    env = tacbench.make(task, observe_rgb=False, max_episode_steps=100)

    def open_hand(e):
        a = e.expert_action()
        a[6] = -1.0
        return a

    info, _, _, grasped = run(env, seed=0, act=open_hand)
    assert not info["success_ever"] and not grasped
    assert info["opening"] < 0.005


@pytest.mark.parametrize("task", DOORS)
@pytest.mark.parametrize("seed", [0, 1])
def test_careless_fast_pull_slips_off_the_handle(task, seed):
    """The same grasp, pulled at the controller's full speed towards a far goal (and never
    grasping again): the door's damping asks more than the grip's friction holds, the handle
    slides out of the pads and the door stops well short of open."""
    env = tacbench.make(task, observe_rgb=False, max_episode_steps=110)
    t = env.task
    t.PULL_SPEED = 1.0
    t.PULL_LEAD = 0.2 if t.JOINT_TYPE == "slide" else 1.0
    t.LOST_STEPS = 10**6
    info, _, _, grasped = run(env, seed=seed)
    assert grasped  # it did hold the handle at first
    assert not info["success_ever"]
    assert info["open_fraction"] < 0.75
    assert not info["grasped"]


def test_hinge_hand_that_does_not_turn_fails():
    """Following the arc with the position alone, keeping the grasp yaw: the knob turns with
    the door and twists against the pads, and the door jams short of open."""
    env = tacbench.make("hinge_door_open", observe_rgb=False)
    env.task.follow_yaw = False
    env.task.LOST_STEPS = 10**6
    info, _, _, _ = run(env, seed=0)
    assert not info["success_ever"]


@pytest.mark.slow
@pytest.mark.parametrize("task", DOORS)
@pytest.mark.parametrize("sensor", ["none", "flexitac"])
def test_expert_success_rate_50_seeds(task, sensor):
    env = tacbench.make(task, sensor=sensor, observe_rgb=False, terminate_on_success=True)
    wins = sum(run(env, seed)[0]["success"] for seed in range(50))
    assert wins >= 45, f"{task}/{sensor}: expert succeeded on {wins}/50 seeds"

"""The door family: experts, rewards, reset ranges, and the physics of holding a handle."""

import numpy as np
import pytest
from taskutil import hold_delay, run_expert, spearman_with_time

import tacbench
from tacbench.sim.transforms import quat_yaw, wrap_angle

DOORS = ["sliding_door_open", "pulling_door_open", "hinge_door_open"]


def ever_grasped(run):
    """Whether both pads ever held the handle."""
    return any(info["grasped"] for info in run.infos)


@pytest.mark.parametrize("task", DOORS)
def test_expert_opens_and_reward_rises(task):
    env = tacbench.make(task, observe_rgb=False, terminate_on_success=True)
    run = run_expert(env, seed=0)
    info, rewards, deepest = run.info, run.rewards, run.deepest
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
    info = run_expert(env, seed=1).info
    assert env.task.expert_phase == "retreat"
    assert info["success"] and info["success_now"]
    assert info["pads_on_handle"] == 0
    assert info["tcp_to_handle"] > 0.05
    assert abs(env.task.privileged_state(env.world)["opening_speed"]) < 1e-3


def test_success_needs_hold_time():
    assert hold_delay(tacbench.make("pulling_door_open", observe_rgb=False)) == 10  # 0.5 s at 20 Hz


@pytest.mark.parametrize("task", DOORS)
def test_reset_distribution_in_documented_ranges(task):
    env = tacbench.make(task, observe_rgb=False)
    t = env.task
    seen = []
    for seed in range(10):
        env.reset(seed=seed)
        pos, yaw = t.frame_pose(env.world)
        assert t.FRAME_X[0] <= pos[0] <= t.FRAME_X[1] and t.FRAME_Y[0] <= pos[1] <= t.FRAME_Y[1]
        assert t.FRAME_YAW[0] - 1e-9 <= yaw <= t.FRAME_YAW[1] + 1e-9
        p = t.get_state()["params"]
        truth = t.privileged_state(env.world)  # friction and damping as the model carries them
        assert t.HANDLE_OFFSET[0] <= p["handle_offset"] <= t.HANDLE_OFFSET[1]
        assert t.FRICTIONLOSS[0] <= truth["frictionloss"] <= t.FRICTIONLOSS[1]
        assert t.DAMPING[0] <= truth["damping"] <= t.DAMPING[1]
        assert truth["damping"] == p["damping"] and truth["frictionloss"] == p["frictionloss"]
        metrics = t.evaluate(env.world)
        assert metrics["opening"] == 0.0 and not metrics["success"] and not metrics["grasped"]
        # The hand is meant to approach with its fingers across the handle: the grasp site's
        # yaw is the frame's (knobs) or a quarter turn from it (the sliding door's bar).
        rel = wrap_angle(quat_yaw(truth["grasp_quat"]) - yaw)
        expected = np.pi / 2 if task == "sliding_door_open" else 0.0
        assert abs(rel - expected) < 1e-6
        seen.append(p["handle_offset"])
    assert np.ptp(seen) > 0.3 * (t.HANDLE_OFFSET[1] - t.HANDLE_OFFSET[0])


def test_set_state_restores_episode_parameters():
    env = tacbench.make("hinge_door_open", observe_rgb=False)
    env.reset(seed=5)
    t, m = env.task, env.world.model
    state = env.get_state()
    before = t.privileged_state(env.world)
    handle = m.geom_pos[m.geom("door_handle").id].copy()  # its place on the door
    env.reset(seed=99)
    assert t.privileged_state(env.world)["damping"] != before["damping"]
    env.set_state(state)
    after = t.privileged_state(env.world)
    assert after["damping"] == before["damping"] and after["frictionloss"] == before["frictionloss"]
    np.testing.assert_array_equal(m.geom_pos[m.geom("door_handle").id], handle)
    np.testing.assert_array_equal(after["grasp_pos"], before["grasp_pos"])


@pytest.mark.parametrize("task", DOORS)
def test_open_gripper_does_not_open_the_door(task):
    """The expert's motions with the gripper never closing: nothing holds the handle."""
    env = tacbench.make(task, observe_rgb=False, max_episode_steps=100)

    def open_hand(e):
        a = e.expert_action()
        a[6] = -1.0
        return a

    run = run_expert(env, seed=0, act=open_hand)
    info, grasped = run.info, ever_grasped(run)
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
    run = run_expert(env, seed=seed)
    info, grasped = run.info, ever_grasped(run)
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
    info = run_expert(env, seed=0).info
    assert not info["success_ever"]


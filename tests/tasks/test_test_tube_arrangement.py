"""Test tube arrangement: pivot in the grasp, rack placement, touch reveals the in-hand angle."""

import mujoco
import numpy as np
import pytest

import tacbench
from tacbench.tasks.base import quat_yaw

TASK = "test_tube_arrangement"


def run_expert(env, seed, max_steps=None):
    """Roll out the expert. Returns the last info, the rewards, the deepest interpenetration [m]
    of (rigid-rigid contacts, contacts with the compliant pads), and the tube's in-hand angle
    [rad] (tube axis to the finger axis) when the pivot ended (None if it never did)."""
    env.reset(seed=seed)
    task, world = env.task, env.world
    pads = {world.model.geom(g).id for g in world.names.pad_geoms}
    rewards, deepest, info, after_pivot = [], [0.0, 0.0], {}, None
    for _ in range(max_steps or env.max_episode_steps):
        _, r, term, trunc, info = env.step(env.expert_action())
        rewards.append(r)
        c = world.data.contact
        for g1, g2, dist in zip(c.geom1, c.geom2, c.dist):
            k = int(g1 in pads or g2 in pads)
            deepest[k] = max(deepest[k], float(-dist))
        if after_pivot is None and task.expert_phase == "lift":
            after_pivot = inhand_angle(env)
        if term or trunc or info["sim_unstable"]:
            break
    return info, np.array(rewards), deepest, after_pivot


def inhand_angle(env):
    """Angle [rad] between the tube axis (bottom -> top) and the finger axis (-hand z)."""
    _, axis = env.task._tube(env.world)
    _, quat = env.world.ee_pose()
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, quat)
    return float(np.arccos(np.clip(axis @ -rot.reshape(3, 3)[:, 2], -1.0, 1.0)))


def spearman_with_time(x):
    ranks = np.argsort(np.argsort(x, kind="stable"), kind="stable")
    return np.corrcoef(ranks, np.arange(len(x)))[0, 1]


def test_expert_pivots_and_places_reward_rises():
    env = tacbench.make(TASK, observe_rgb=False, terminate_on_success=True)
    info, rewards, deepest, after_pivot = run_expert(env, seed=0)
    assert info["success"] and not info["sim_unstable"], info
    assert abs(env.task.get_state()["inhand"]["angle"]) > np.deg2rad(50)  # seed 0: a large angle
    # The pivot really turned the tube in the grasp (not the hand): about 57 deg to under 3 deg.
    assert after_pivot is not None and after_pivot < np.deg2rad(3.0)
    assert spearman_with_time(rewards) > 0.8
    assert rewards[-1] == 7.0
    # Rigid parts interpenetrate by less than 0.5 mm, the compliant pads by less than 3 mm.
    assert deepest[0] < 5e-4, deepest
    assert deepest[1] < 3e-3, deepest


def test_reset_distribution_in_documented_ranges():
    env = tacbench.make(TASK, observe_rgb=False)
    t = env.task
    targets = set()
    for seed in range(10):
        env.reset(seed=seed)
        state = t.get_state()
        angle = state["inhand"]["angle"]
        assert t.INHAND_ANGLE[0] <= abs(angle) <= t.INHAND_ANGLE[1]
        # The physical tube sits at that angle in the hand (after the settling steps).
        assert abs(inhand_angle(env) - abs(angle)) < np.deg2rad(1.0)
        clearance = env.world.fingertip_offset - state["inhand"]["top"]
        assert t.TOP_CLEARANCE[0] - 1e-9 <= clearance <= t.TOP_CLEARANCE[1] + 1e-9
        d = env.world.data
        rack = d.mocap_pos[t._rack_mocap]
        assert t.RACK_X[0] <= rack[0] <= t.RACK_X[1] and t.RACK_Y[0] <= abs(rack[1]) <= t.RACK_Y[1]
        assert t.RACK_YAW[0] - 1e-9 <= quat_yaw(d.mocap_quat[t._rack_mocap]) <= t.RACK_YAW[1] + 1e-9
        tcp, _ = env.world.ee_pose()
        assert t.START_X[0] - 0.002 <= tcp[0] <= t.START_X[1] + 0.002
        assert t.START_Y[0] - 0.002 <= abs(tcp[1]) <= t.START_Y[1] + 0.002 and tcp[1] * rack[1] < 0
        np.testing.assert_allclose(d.mocap_pos[t._mark_mocap], t._slot_mouth(env.world))
        targets.add(state["target"])
        m = t.evaluate(env.world)
        assert m["tube_in_hand"] and not m["success"]
    assert targets == {0, 1, 2}


def test_touch_reveals_inhand_angle():
    """The principal axis of the left pad's contact depth is the in-hand angle, sign included."""
    env = tacbench.make(TASK, sensor="gelsight_mini", observe_rgb=False)
    px, py = env.sensor.depth_pitch_mm
    for seed in range(4):
        env.reset(seed=seed)
        depth = env.tactile_raw()["depth"][0]
        ys, xs = np.nonzero(depth > 0.3 * depth.max())
        w = depth[ys, xs]
        pts = np.stack([(xs - np.average(xs, weights=w)) * px, (ys - np.average(ys, weights=w)) * py], 1)
        _, vecs = np.linalg.eigh((pts * w[:, None]).T @ pts)
        line = np.degrees(np.arctan2(vecs[0, 1], vecs[1, 1]))  # from the pad's y axis
        line = (line + 90.0) % 180.0 - 90.0
        true = np.degrees(env.task.get_state()["inhand"]["angle"])
        assert abs(line - true) < 6.0, (seed, line, true)


def test_placing_without_reorientation_jams():
    """The same expert without the pivot aims the tilted tube's true bottom at the cup: the tube
    jams a few millimetres in and never succeeds."""
    env = tacbench.make(TASK, observe_rgb=False, max_episode_steps=90)
    env.task.reorient = False
    for seed in (0, 1):  # in-hand angles -57 and -43 deg
        env.reset(seed=seed)
        deepest_in_hole, info = -1.0, {}
        for _ in range(90):
            _, _, _, trunc, info = env.step(env.expert_action())
            if info["lateral_error"] < env.task.HOLE_RADIUS:
                deepest_in_hole = max(deepest_in_hole, info["insertion_depth"])
            if trunc:
                break
        assert env.task.expert_phase == "retreat"  # it tried: inserted, released
        assert not info["success_ever"]
        assert deepest_in_hole < 0.010


def test_state_round_trip_mid_pivot():
    env = tacbench.make(TASK, observe_rgb=False)
    env.reset(seed=1)
    while env.task.expert_phase != "pivot":
        env.step(env.expert_action())
    for _ in range(5):
        env.step(env.expert_action())
    state = env.get_state()
    rollout = [env.step(env.expert_action())[0]["proprio"].copy() for _ in range(8)]
    env.reset(seed=4)
    env.set_state(state)
    for proprio in rollout:
        np.testing.assert_array_equal(env.step(env.expert_action())[0]["proprio"], proprio)


@pytest.mark.slow
@pytest.mark.parametrize("sensor", ["none", "flexitac"])
def test_expert_success_rate_and_stability_50_seeds(sensor):
    env = tacbench.make(TASK, sensor=sensor, observe_rgb=False, terminate_on_success=True)
    wins, worst = 0, [0.0, 0.0]
    for seed in range(50):
        info, _, deepest, _ = run_expert(env, seed)
        assert not info["sim_unstable"], seed
        wins += info["success"]
        worst = [max(a, b) for a, b in zip(worst, deepest)]
    assert wins >= 45, f"{sensor}: expert succeeded on {wins}/50 seeds"
    assert worst[0] < 5e-4 and worst[1] < 3e-3, worst

"""Test tube arrangement: pivot in the grasp, rack placement, touch reveals the in-hand angle."""

import numpy as np
from taskutil import run_expert, spearman_with_time

import tacbench
from tacbench.sim.transforms import quat_to_mat, quat_yaw

TASK = "test_tube_arrangement"


def inhand_angle(env):
    """Angle [rad] between the tube axis (bottom -> top) and the finger axis (-hand z)."""
    axis = env.task.privileged_state(env.world)["tube_axis"]
    _, quat = env.world.ee_pose()
    return float(np.arccos(np.clip(axis @ -quat_to_mat(quat)[:, 2], -1.0, 1.0)))


def test_expert_pivots_and_places_reward_rises():
    env = tacbench.make(TASK, observe_rgb=False, terminate_on_success=True)
    run = run_expert(env, seed=0, record=inhand_angle)
    info, rewards, deepest = run.info, run.rewards, run.deepest
    # The in-hand angle when the pivot ended (the first step after which the expert lifts).
    after_pivot = next((a for p, a in zip(run.phases[1:], run.records[1:]) if p == "lift"), None)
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
        d, truth = env.world.data, t.privileged_state(env.world)
        rack = truth["rack_pos"]
        assert t.RACK_X[0] <= rack[0] <= t.RACK_X[1] and t.RACK_Y[0] <= abs(rack[1]) <= t.RACK_Y[1]
        assert t.RACK_YAW[0] - 1e-9 <= quat_yaw(truth["rack_quat"]) <= t.RACK_YAW[1] + 1e-9
        tcp, _ = env.world.ee_pose()
        assert t.START_X[0] - 0.002 <= tcp[0] <= t.START_X[1] + 0.002
        assert t.START_Y[0] - 0.002 <= abs(tcp[1]) <= t.START_Y[1] + 0.002 and tcp[1] * rack[1] < 0
        mark = d.mocap_pos[env.world.model.body("rack_target").mocapid[0]]  # the green rim
        np.testing.assert_allclose(mark, truth["target_mouth"])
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


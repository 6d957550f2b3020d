"""Screw nut bolt: the expert threads the nut, the reward rises, and the thread is honest (the nut
advances only by turning the right way)."""

import numpy as np
from taskutil import nut_turns, nut_yaw, run_expert, spearman_with_time

import tacbench
from tacbench.sim.transforms import quat_yaw
from tacbench.tasks.base import pose_action


def seat_nut(env, seed):
    """Run the expert until the nut has seated on the thread (its first turn is about to start)."""
    env.reset(seed=seed)
    for _ in range(80):
        env.step(env.expert_action())
        if env.task.expert_phase == "turn":
            return env.task.evaluate(env.world)
    raise AssertionError("the expert did not seat the nut")


def test_expert_threads_the_nut_and_reward_rises():
    env = tacbench.make("screw_nut_bolt", observe_rgb=False, terminate_on_success=True)
    run = run_expert(env, seed=0, record=nut_yaw)
    info, rewards, deepest, turned = run.info, run.rewards, run.deepest, nut_turns(run)
    assert info["success"] and not info["sim_unstable"], info
    assert info["advance"] >= env.task.SUCCESS_ADVANCE
    assert turned >= 1.0  # the nut really turned a full turn along the thread
    assert spearman_with_time(rewards) > 0.8
    assert deepest[0] < 5e-4  # rigid parts (tabs on the thread, nut on the core)
    assert deepest[1] < 3e-3  # the compliant pads


def test_reset_distribution_in_documented_ranges():
    env = tacbench.make("screw_nut_bolt", observe_rgb=False)
    t = env.task
    for seed in range(10):
        env.reset(seed=seed)
        truth = t.privileged_state(env.world)
        pos, quat = truth["bolt_pos"], truth["bolt_quat"]
        assert t.BOLT_X[0] <= pos[0] <= t.BOLT_X[1] and t.BOLT_Y[0] <= pos[1] <= t.BOLT_Y[1]
        assert pos[2] == 0.0 and abs(quat[1]) < 1e-12 and abs(quat[2]) < 1e-12
        inhand = t.get_state()["inhand"]
        assert t.INHAND_X[0] <= inhand["x"] <= t.INHAND_X[1]
        assert t.INHAND_Z[0] <= inhand["z"] <= t.INHAND_Z[1]
        assert t.INHAND_TILT[0] <= inhand["tilt"] <= t.INHAND_TILT[1]
        m = t.evaluate(env.world)
        assert m["nut_in_hand"] and not m["success"]
        lo, hi = t.START_HEIGHT
        assert -hi - 0.002 < m["advance"] < -lo + 0.002  # nut above the bolt, as sampled
        assert m["lateral_error"] < np.sqrt(2) * t.START_OFFSET_XY + 0.003


def test_pressing_without_turning_does_not_advance():
    """Seated on the thread, the nut pushed straight down at about 20 N stays put."""
    env = tacbench.make("screw_nut_bolt", observe_rgb=False)
    seated = seat_nut(env, seed=1)
    w, d = env.world, env.world.data
    yaw0 = nut_yaw(env)
    quat = d.mocap_quat[w.mocap_id].copy()
    for _ in range(40):
        tcp, _ = w.ee_pose()
        _, _, _, _, info = env.step(pose_action(w, tcp - np.array([0, 0, 0.004]), quat, close=True))
    assert info["nut_in_hand"] and not info["sim_unstable"]
    assert abs(info["advance"] - seated["advance"]) < 5e-4
    assert info["advance"] < env.task.PITCH + 5e-4  # still within the first thread
    assert abs(nut_yaw(env) - yaw0) < 0.02


def test_turning_the_wrong_way_does_not_thread():
    """Turned counter-clockwise (pressed down), the nut climbs the thread to its start and drops
    off it, a pitch down onto the turn below, and climbs again: it never gets further down."""
    env = tacbench.make("screw_nut_bolt", observe_rgb=False)
    task = env.task
    seated = seat_nut(env, seed=5)  # seated 0.5 mm below the engagement height
    w, d = env.world, env.world.data
    advance = []
    for _ in range(60):
        truth = task.privileged_state(w)
        nut_p, nut_q, bolt_p = truth["nut_pos"], truth["nut_quat"], truth["bolt_pos"]
        goal = np.array([bolt_p[0], bolt_p[1], nut_p[2] - task.PRESS])
        # Step the hand's yaw from its controller target, as the expert does (the pose lags).
        step = quat_yaw(d.mocap_quat[w.mocap_id]) + task.TURN_RATE - quat_yaw(w.ee_pose()[1])
        pos, quat = task._hand_goal(w, goal, quat_yaw(nut_q) + step, centre=True)
        _, _, _, _, info = env.step(pose_action(w, pos, quat, close=True))
        advance.append(info["advance"])
        assert not info["success_now"]
    assert info["nut_in_hand"] and not info["sim_unstable"]
    drop = int(np.argmax(np.diff(advance)))
    assert min(advance[: drop + 1]) < seated["advance"] - 1e-4  # climbed towards the start
    assert max(advance[drop:]) - min(advance[: drop + 1]) > 3e-3  # fell off it
    assert max(advance) < task.PITCH + 5e-4  # but never more than a pitch down
    assert advance[-1] < max(advance) - 2e-4  # and climbs again


"""Screw nut bolt: the expert threads the nut, the reward rises, and the thread is honest (the nut
advances only by turning the right way)."""

import numpy as np
import pytest

import tacbench
from tacbench.tasks.base import pose_action, quat_yaw


def run_expert(env, seed):
    """Last info, rewards, deepest interpenetration [m] (rigid-rigid, with the pads), and the
    nut's turning [turns, clockwise positive] from the moment it seats on the thread."""
    env.reset(seed=seed)
    task, d = env.task, env.world.data
    pads = [env.world.model.geom(g).id for g in env.world.names.pad_geoms]
    rewards, deepest, info = [], [0.0, 0.0], {}
    prev, turned, seated = quat_yaw(d.xquat[task._nut_body]), 0.0, False
    for _ in range(env.max_episode_steps):
        phase = task.expert_phase
        _, r, term, trunc, info = env.step(env.expert_action())
        rewards.append(r)
        yaw = quat_yaw(d.xquat[task._nut_body])
        if seated:
            turned -= (yaw - prev + np.pi) % (2 * np.pi) - np.pi
        prev = yaw
        seated = seated or (phase == "descend" and task.expert_phase == "turn")
        c = d.contact
        for g1, g2, dist in zip(c.geom1, c.geom2, c.dist):
            k = int(g1 in pads or g2 in pads)
            deepest[k] = max(deepest[k], float(-dist))
        if term or trunc or info["sim_unstable"]:
            break
    return info, np.array(rewards), deepest, turned / (2 * np.pi)


def spearman_with_time(x):
    ranks = np.argsort(np.argsort(x, kind="stable"), kind="stable")
    return np.corrcoef(ranks, np.arange(len(x)))[0, 1]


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
    info, rewards, deepest, turned = run_expert(env, seed=0)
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
        pos, quat = t._bolt_pose(env.world)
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
    yaw0 = quat_yaw(d.xquat[env.task._nut_body])
    quat = d.mocap_quat[w.mocap_id].copy()
    for _ in range(40):
        tcp, _ = w.ee_pose()
        _, _, _, _, info = env.step(pose_action(w, tcp - np.array([0, 0, 0.004]), quat, close=True))
    assert info["nut_in_hand"] and not info["sim_unstable"]
    assert abs(info["advance"] - seated["advance"]) < 5e-4
    assert info["advance"] < env.task.PITCH + 5e-4  # still within the first thread
    assert abs(quat_yaw(d.xquat[env.task._nut_body]) - yaw0) < 0.02


def test_turning_the_wrong_way_does_not_thread():
    """Turned counter-clockwise (pressed down), the nut climbs the thread to its start and drops
    off it, a pitch down onto the turn below, and climbs again: it never gets further down."""
    env = tacbench.make("screw_nut_bolt", observe_rgb=False)
    task = env.task
    seated = seat_nut(env, seed=5)  # seated 0.5 mm below the engagement height
    w, d = env.world, env.world.data
    advance = []
    for _ in range(60):
        nut_p, nut_q = task._nut_pose(w)
        bolt_p, _ = task._bolt_pose(w)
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


@pytest.mark.slow
@pytest.mark.parametrize("sensor", ["none", "flexitac"])
def test_expert_success_rate_50_seeds(sensor):
    env = tacbench.make("screw_nut_bolt", sensor=sensor, observe_rgb=False, terminate_on_success=True)
    wins, deepest = 0, [0.0, 0.0]
    for seed in range(50):
        info, _, deep, turned = run_expert(env, seed)
        assert not info["sim_unstable"], seed
        if info["success"]:
            wins += 1
            assert turned >= 1.0, (seed, turned)
        deepest = [max(a, b) for a, b in zip(deepest, deep)]
    assert wins >= 40, f"screw_nut_bolt/{sensor}: expert succeeded on {wins}/50 seeds"
    assert deepest[0] < 5e-4, deepest

"""Gears assembly: expert, reward, reset ranges, tooth phase blocking, meshing, physics."""

import numpy as np
import pytest

import tacbench
from tacbench.tasks.base import quat_yaw

TASK = "gears_assembly"


def run_expert(env, seed, track_penetration=False, steps=None):
    """Returns the last info, the rewards, and the deepest interpenetration [m] of (rigid-rigid
    contacts, contacts with the compliant finger pads)."""
    env.reset(seed=seed)
    rewards, deepest, info = [], [0.0, 0.0], {}
    pads = [env.world.model.geom(g).id for g in env.world.names.pad_geoms]
    for _ in range(steps or env.max_episode_steps):
        _, r, term, trunc, info = env.step(env.expert_action())
        rewards.append(r)
        if track_penetration:
            d = env.world.data
            assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
            c = d.contact
            for g1, g2, dist in zip(c.geom1, c.geom2, c.dist):
                k = int(g1 in pads or g2 in pads)
                deepest[k] = max(deepest[k], float(-dist))
        if term or trunc or info["sim_unstable"]:
            break
    return info, np.array(rewards), deepest


def spearman_with_time(x):
    ranks = np.argsort(np.argsort(x, kind="stable"), kind="stable")
    return np.corrcoef(ranks, np.arange(len(x)))[0, 1]


def test_expert_meshes_and_reward_rises():
    env = tacbench.make(TASK, observe_rgb=False, terminate_on_success=True)
    info, rewards, deepest = run_expert(env, seed=0, track_penetration=True)
    assert info["success"], info
    assert info["seated"] and info["meshed"] and not info["gear_in_hand"]
    assert not info["sim_unstable"]
    assert spearman_with_time(rewards) > 0.8
    # Rigid parts interpenetrate by less than 0.5 mm, the compliant pads by less than 3 mm.
    assert deepest[0] < 5e-4
    assert deepest[1] < 3e-3


def test_seated_gear_turns_the_neighbour():
    """Meshing: a torque on the seated gear (gripper open, hand away) turns the neighbour's
    hinge by minus the gear's angle, within the backlash; with the gear taken off the shaft the
    same torque leaves the neighbour still."""
    env = tacbench.make(TASK, observe_rgb=False)
    info, _, _ = run_expert(env, seed=1, steps=60)
    assert info["success"] and env.task.expert_phase == "retreat"
    task, d = env.task, env.world.data

    def turn(steps=10, torque=0.01):
        prev, gear_turn = quat_yaw(d.xquat[task._gear_body]), 0.0
        n0 = task.neighbour_angle(env.world)
        d.xfrc_applied[task._gear_body, 5] = torque
        for _ in range(steps):
            _, _, _, _, info = env.step(env.expert_action())
            y = quat_yaw(d.xquat[task._gear_body])
            gear_turn += (y - prev + np.pi) % (2 * np.pi) - np.pi
            prev = y
        d.xfrc_applied[task._gear_body] = 0.0
        return gear_turn, task.neighbour_angle(env.world) - n0, info

    gear_turn, neigh_turn, info = turn()
    assert gear_turn > 0.5  # more than a tooth pitch (0.52 rad)
    assert abs(neigh_turn + gear_turn) < 0.15  # ratio -1 within the backlash
    assert info["seated"] and info["meshed"]

    # Control: the gear lifted off the shaft and held up there; the neighbour does not move.
    adr = env.world.model.jnt_qposadr[task._gear_joint]
    d.qpos[adr + 2] += 0.04  # teeth 28 mm above the neighbour, hub clear of the open hand
    d.qvel[:] = 0.0
    env.world.forward()
    env.world.model.body_gravcomp[task._gear_body] = 1.0
    try:
        gear_turn, neigh_turn, _ = turn(torque=2e-4)  # free, it spins up fast: a small torque
    finally:
        env.world.model.body_gravcomp[task._gear_body] = 0.0
    assert gear_turn > 0.5 and abs(neigh_turn) < 1e-3


def test_gear_out_of_phase_does_not_seat():
    """Half a pitch out of phase (tooth on tooth) the gear sits on the neighbour's tooth tops,
    about a face width (12 mm) high, however the expert presses and wiggles."""
    env = tacbench.make(TASK, observe_rgb=False)
    env.task.phase_bias = np.pi / env.task.TEETH
    info, _, _ = run_expert(env, seed=0, steps=70)
    assert env.task.expert_phase == "insert"
    assert info["gear_height"] > 0.010
    assert not info["seated"] and not info["meshed"] and not info["success_ever"]


def test_reset_distribution_in_documented_ranges():
    env = tacbench.make(TASK, observe_rgb=False)
    t = env.task
    phases = []
    for seed in range(10):
        env.reset(seed=seed)
        seat, byaw = t._seat(env.world)
        assert t.BASE_X[0] <= seat[0] <= t.BASE_X[1] and t.BASE_Y[0] <= seat[1] <= t.BASE_Y[1]
        assert t.BASE_YAW[0] - 1e-9 <= byaw <= t.BASE_YAW[1] + 1e-9
        inhand = t.get_state()["inhand"]
        assert t.INHAND_X[0] <= inhand["x"] <= t.INHAND_X[1]
        assert 0.0 <= inhand["yaw"] < t.tooth_pitch
        clearance = inhand["grasp_z"] - env.world.fingertip_offset - t.BOSS_H - t.FACE
        assert t.FINGERTIP_CLEARANCE[0] - 1e-9 <= clearance <= t.FINGERTIP_CLEARANCE[1] + 1e-9
        m = t.evaluate(env.world)
        assert m["gear_in_hand"] and not m["seated"] and not m["success"]
        # The gear starts held above its seat (30-50 mm, less what settling in the grip moved).
        assert 0.025 < m["gear_height"] < 0.055 and m["lateral_error"] < 0.015 * np.sqrt(2) + 0.003
        phases.append(m["phase_error"])
    assert np.ptp(phases) > 0.2  # the phase to correct varies over most of the pitch


@pytest.mark.slow
@pytest.mark.parametrize("sensor", ["none", "flexitac"])
def test_expert_success_rate_50_seeds(sensor):
    env = tacbench.make(TASK, sensor=sensor, observe_rgb=False, terminate_on_success=True)
    deepest = [0.0, 0.0]
    wins = 0
    for seed in range(50):
        info, _, deep = run_expert(env, seed, track_penetration=True)
        wins += info["success"]
        deepest = [max(a, b) for a, b in zip(deepest, deep)]
    assert wins >= 45, f"{sensor}: expert succeeded on {wins}/50 seeds"
    assert deepest[0] < 5e-4 and deepest[1] < 3e-3, deepest

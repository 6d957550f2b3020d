"""Gears assembly: expert, reward, reset ranges, tooth phase blocking, meshing, physics."""

import numpy as np
from taskutil import run_expert, spearman_with_time

import tacbench
from tacbench.sim.transforms import quat_yaw, wrap_angle

TASK = "gears_assembly"


def test_expert_meshes_and_reward_rises():
    env = tacbench.make(TASK, observe_rgb=False, terminate_on_success=True)
    run = run_expert(env, seed=0)
    info, rewards, deepest = run.info, run.rewards, run.deepest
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
    info = run_expert(env, seed=1, steps=60).info
    assert info["success"] and env.task.expert_phase == "retreat"
    task, m, d = env.task, env.world.model, env.world.data
    gear = m.body("gear").id

    def gear_yaw():
        return quat_yaw(task.privileged_state(env.world)["gear_quat"])

    def turn(steps=10, torque=0.01):
        prev, gear_turn = gear_yaw(), 0.0
        n0 = task.neighbour_angle(env.world)
        d.xfrc_applied[gear, 5] = torque
        for _ in range(steps):
            _, _, _, _, info = env.step(env.expert_action())
            y = gear_yaw()
            gear_turn += wrap_angle(y - prev)
            prev = y
        d.xfrc_applied[gear] = 0.0
        return gear_turn, task.neighbour_angle(env.world) - n0, info

    gear_turn, neigh_turn, info = turn()
    assert gear_turn > 0.5  # more than a tooth pitch (0.52 rad)
    assert abs(neigh_turn + gear_turn) < 0.15  # ratio -1 within the backlash
    assert info["seated"] and info["meshed"]

    # Control: the gear lifted off the shaft and held up there; the neighbour does not move.
    adr = m.jnt_qposadr[m.joint("gear_joint").id]
    d.qpos[adr + 2] += 0.04  # teeth 28 mm above the neighbour, hub clear of the open hand
    d.qvel[:] = 0.0
    env.world.forward()
    m.body_gravcomp[gear] = 1.0
    try:
        gear_turn, neigh_turn, _ = turn(torque=2e-4)  # free, it spins up fast: a small torque
    finally:
        m.body_gravcomp[gear] = 0.0
    assert gear_turn > 0.5 and abs(neigh_turn) < 1e-3


def test_gear_out_of_phase_does_not_seat():
    """Half a pitch out of phase (tooth on tooth) the gear sits on the neighbour's tooth tops,
    about a face width (12 mm) high, however the expert presses and wiggles."""
    env = tacbench.make(TASK, observe_rgb=False)
    env.task.phase_bias = np.pi / env.task.TEETH
    info = run_expert(env, seed=0, steps=70).info
    assert env.task.expert_phase == "insert"
    assert info["gear_height"] > 0.010
    assert not info["seated"] and not info["meshed"] and not info["success_ever"]


def test_reset_distribution_in_documented_ranges():
    env = tacbench.make(TASK, observe_rgb=False)
    t = env.task
    phases = []
    for seed in range(10):
        env.reset(seed=seed)
        truth = t.privileged_state(env.world)
        seat, byaw = truth["seat_pos"], truth["base_yaw"]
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


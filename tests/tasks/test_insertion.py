"""The insertion family: experts, rewards, keyed geometry, physics soundness."""

import numpy as np
import pytest

import tacbench
from tacbench.tasks.base import quat_yaw

INSERTION = ["peg_insertion", "usb_insertion", "plug_insertion", "blind_insertion"]


def run_expert(env, seed, track_penetration=False):
    """Returns the last info, the rewards, and the deepest interpenetration [m] of (rigid-rigid
    contacts, contacts with the compliant finger pads)."""
    env.reset(seed=seed)
    rewards, deepest, info = [], [0.0, 0.0], {}
    pads = [env.world.model.geom(g).id for g in env.world.names.pad_geoms]
    for _ in range(env.max_episode_steps):
        _, r, term, trunc, info = env.step(env.expert_action())
        rewards.append(r)
        if track_penetration:
            c = env.world.data.contact
            for g1, g2, dist in zip(c.geom1, c.geom2, c.dist):
                k = int(g1 in pads or g2 in pads)
                deepest[k] = max(deepest[k], float(-dist))
        if term or trunc or info["sim_unstable"]:
            break
    return info, np.array(rewards), deepest


def spearman_with_time(x):
    ranks = np.argsort(np.argsort(x, kind="stable"), kind="stable")
    return np.corrcoef(ranks, np.arange(len(x)))[0, 1]


@pytest.mark.parametrize("task", INSERTION)
def test_expert_inserts_and_reward_rises(task):
    env = tacbench.make(task, observe_rgb=False, terminate_on_success=True)
    info, rewards, deepest = run_expert(env, seed=0, track_penetration=True)
    assert info["success"], info
    assert not info["sim_unstable"]
    # Blind insertion's search spirals around a wrong prior, so the distance to the true hole
    # (and the reward) rises and falls until the hole is found; the other experts go straight.
    assert spearman_with_time(rewards) > (0.5 if task == "blind_insertion" else 0.8)
    # No tunnelling or exploding contacts: rigid parts interpenetrate by less than 0.75 mm; the
    # compliant pads (about 0.7 mm at the 20 N grip) by less than 3 mm, the gel's depth limit.
    # The rigid bound is set from measurements, because MuJoCo is bit-exact per build and CPU,
    # not across CPUs: over seeds 0-19 the deepest rigid contact was 0.53 mm on an AMD EPYC
    # (blind insertion, seed 0: the peg pushed up against the palm at about 33 N while the search
    # presses down) and below 0.5 mm on the Intel machine the bound was first set on; peg, USB
    # and plug stay under 0.02 mm. 0.75 mm leaves 40% margin over the worst case seen.
    assert deepest[0] < 7.5e-4
    assert deepest[1] < 3e-3


@pytest.mark.parametrize("task", INSERTION)
def test_reset_distribution_in_documented_ranges(task):
    env = tacbench.make(task, observe_rgb=False)
    t = env.task
    for seed in range(10):
        env.reset(seed=seed)
        pos, quat = t._socket_pose(env.world)
        assert t.SOCKET_X[0] <= pos[0] <= t.SOCKET_X[1] and t.SOCKET_Y[0] <= pos[1] <= t.SOCKET_Y[1]
        assert t.SOCKET_YAW[0] - 1e-9 <= quat_yaw(quat) <= t.SOCKET_YAW[1] + 1e-9
        inhand = t.get_state()["inhand"]
        assert t.INHAND_TILT[0] <= inhand["tilt"] <= t.INHAND_TILT[1]
        assert t.INHAND_X[0] <= inhand["x"] <= t.INHAND_X[1]
        protrusion = inhand["grasp_z"] - env.world.fingertip_offset
        assert t.PLUG_PROTRUSION[0] - 1e-9 <= protrusion <= t.PLUG_PROTRUSION[1] + 1e-9
        m = t.evaluate(env.world)
        assert m["plug_in_hand"] and not m["success"]


def test_usb_plug_is_keyed():
    """Turned half a turn, the USB plug does not go in (the key ridge meets the port face)."""
    env = tacbench.make("usb_insertion", observe_rgb=False)
    env.reset(seed=0)
    task = env.task
    task.SYMMETRY = 2  # let the expert accept the flipped orientation ...
    m = env.world.data.mocap_quat[task._socket_mocap]
    flipped = np.array([np.cos(np.pi / 2), 0, 0, np.sin(np.pi / 2)])
    import mujoco

    mujoco.mju_mulQuat(m, m.copy(), flipped)  # ... by turning the port half a turn
    env.world.forward()
    for _ in range(env.max_episode_steps):
        _, _, _, trunc, info = env.step(env.expert_action())
        if trunc:
            break
    assert not info["success_ever"]
    assert info["insertion_depth"] < 0.001


def test_blind_insertion_camera_is_dark():
    env = tacbench.make("blind_insertion")
    obs, _ = env.reset(seed=0)
    lit = tacbench.make("peg_insertion").reset(seed=0)[0]
    assert obs["rgb"].mean() < 0.25 * lit["rgb"].mean()


@pytest.mark.slow
@pytest.mark.parametrize("task", INSERTION)
@pytest.mark.parametrize("sensor", ["none", "flexitac"])
def test_expert_success_rate_50_seeds(task, sensor):
    env = tacbench.make(task, sensor=sensor, observe_rgb=False, terminate_on_success=True)
    wins = sum(run_expert(env, seed)[0]["success"] for seed in range(50))
    assert wins >= 45, f"{task}/{sensor}: expert succeeded on {wins}/50 seeds"


@pytest.mark.slow
@pytest.mark.parametrize("task", INSERTION)
def test_vision_only_policy_cannot_match_the_expert(task):
    """Without touch the in-hand pose is unknown: the same expert assuming the nominal grasp
    (and, for blind insertion, the centre of the hole's range) fails most episodes."""
    env = tacbench.make(task, observe_rgb=False, terminate_on_success=True)
    env.task.privileged_inhand = False
    env.task.prior_from_range = True
    wins = sum(run_expert(env, seed)[0]["success"] for seed in range(20))
    assert wins <= 6, f"{task}: camera-only policy succeeded on {wins}/20"

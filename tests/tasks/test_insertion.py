"""The insertion family: experts, rewards, keyed geometry, physics soundness."""

import numpy as np
import pytest
from taskutil import assert_socket_and_inhand_in_ranges, run_expert, spearman_with_time

import tacbench
from tacbench.sim.transforms import quat_mul, yaw_quat

INSERTION = ["peg_insertion", "usb_insertion", "plug_insertion", "blind_insertion"]


@pytest.mark.parametrize("task", INSERTION)
def test_expert_inserts_and_reward_rises(task):
    env = tacbench.make(task, observe_rgb=False, terminate_on_success=True)
    run = run_expert(env, seed=0)
    info, rewards, deepest = run.info, run.rewards, run.deepest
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
        inhand = t.get_state()["inhand"]
        assert_socket_and_inhand_in_ranges(t, t.privileged_state(env.world), inhand)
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
    m = env.world.data.mocap_quat[env.world.model.body("socket").mocapid[0]]
    m[:] = quat_mul(m.copy(), yaw_quat(np.pi))  # ... by turning the port half a turn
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
def test_vision_only_policy_cannot_match_the_expert(task):
    """Without touch the in-hand pose is unknown: the same expert assuming the nominal grasp
    (and, for blind insertion, the centre of the hole's range) fails most episodes."""
    env = tacbench.make(task, observe_rgb=False, terminate_on_success=True)
    env.task.privileged_inhand = False
    env.task.prior_from_range = True
    wins = sum(run_expert(env, seed).info["success"] for seed in range(20))
    assert wins <= 6, f"{task}: camera-only policy succeeded on {wins}/20"

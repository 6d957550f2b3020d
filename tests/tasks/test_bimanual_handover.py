"""The ALOHA handover: the touch-confirmed release, the success predicate, the reward."""

import numpy as np
import pytest

import tacbench


def _expert(sensor="none", seed=0, raw=False):
    env = tacbench.make("bimanual_handover", sensor=sensor, observe_rgb=False)
    env.reset(seed=seed)
    steps = []
    for _ in range(env.max_episode_steps):
        a = env.expert_action()
        phase = env.task.expert_phase
        _, r, _, _, info = env.step(a)
        if raw:
            info = {**info, "force": env.tactile_raw()["normal_force"].copy()}
        steps.append((phase, a, r, info))
        if info["success"]:
            break
    return env, steps


def test_the_left_hand_lets_go_only_after_the_right_one_feels_the_bar():
    env, steps = _expert("flexitac", raw=True)
    assert steps[-1][3]["success"]
    grasped = [i for i, (_, _, _, info) in enumerate(steps) if info["left_holds"]]
    opened = next(i for i in range(grasped[0], len(steps)) if steps[i][1][6] < 0)  # left opens
    # The receiving pads held the bar for SQUEEZE_STEPS settled steps before that, and their
    # sensors read it: both right pads (rows 2, 3) press on the bar with the grip force.
    before = range(opened - env.task.SQUEEZE_STEPS, opened)
    assert all(steps[i][3]["right_holds"] for i in before)
    grip = env.unwrapped.world.cfg.robot.grip_force
    for i in before:
        np.testing.assert_allclose(steps[i][3]["force"], [grip] * 4, rtol=0.1)
    assert not any(info["right_holds"] for _, _, _, info in steps[: grasped[0]])
    # While only the left hand holds it, only the left arm's pads (rows 0, 1) read force.
    lifting = [info["force"] for phase, _, _, info in steps if phase == "lift" and info["left_holds"]]
    assert lifting and all(f[0] > 1 and f[1] > 1 and f[2] == 0 and f[3] == 0 for f in lifting)
    env.close()


def test_each_arms_pads_are_its_own_tactile_keys():
    """Squeezing the bar with the left hand indents the left arm's two pads, not the right's."""
    env = tacbench.make("bimanual_handover", sensor="gelsight_mini", observe_rgb=False, tactile_mode="depth")
    env.reset(seed=0)
    obs = None
    for _ in range(120):
        a = env.expert_action()
        obs, _, _, _, info = env.step(a)
        if env.task.expert_phase == "lift" and info["left_holds"]:
            break
    depth = {k: float(v.max()) for k, v in obs.items() if k.startswith("tactile_")}
    assert depth["tactile_left_left"] > 1e-4 and depth["tactile_left_right"] > 1e-4, depth
    assert depth["tactile_right_left"] == 0 and depth["tactile_right_right"] == 0, depth
    env.close()


def test_state_round_trips_through_the_handover():
    """Snapshots inside the receive and squeeze phases replay exactly (the expert's flags and
    counters are in the task state)."""
    env = tacbench.make("bimanual_handover", observe_rgb=False)
    env.reset(seed=4)
    snaps = {}
    while len(snaps) < 2:
        task = env.task
        if task.expert_phase == "receive" and task._receive_down:  # on the way down to the bar
            snaps.setdefault("receive", env.get_state())
        if task.expert_phase == "squeeze" and task._counter >= 1:  # confirmation under way
            snaps.setdefault("squeeze", env.get_state())
        env.step(env.expert_action())
    for state in snaps.values():
        env.set_state(state)
        first = [env.step(env.expert_action())[0]["proprio"].copy() for _ in range(25)]
        env.reset(seed=9)
        env.set_state(state)
        again = [env.step(env.expert_action())[0]["proprio"].copy() for _ in range(25)]
        np.testing.assert_array_equal(np.array(first), np.array(again))
    env.close()


def test_rewards_rise_along_the_handover():
    env, steps = _expert()
    # Rewards rise along the phases and stay inside the declared range.
    lo, hi = env.task.REWARD_RANGE
    assert all(lo <= r <= hi for _, _, r, _ in steps)
    means = {}
    for phase, _, r, _ in steps:
        means.setdefault(phase, []).append(r)
    order = [np.mean(means[p]) for p in env.task.EXPERT_PHASES if p in means]
    assert order == sorted(order)
    env.close()


def test_without_the_receiving_grasp_the_left_hand_never_lets_go():
    env = tacbench.make("bimanual_handover", observe_rgb=False)
    env.reset(seed=1)
    for _ in range(200):  # the expert, but the right hand never closes
        a = env.expert_action()
        a[13] = -1.0
        _, _, _, _, info = env.step(a)
        assert not info["success"]
    assert env.task.expert_phase == "squeeze" and info["left_holds"] and info["bar_height"] > 0.15
    env.close()


@pytest.mark.parametrize("sensor", ["none", "gelsight_mini"])
def test_expert_succeeds_on_a_few_seeds(sensor):
    for seed in (2, 3):
        _, steps = _expert(sensor, seed)
        assert steps[-1][3]["success"], (sensor, seed)

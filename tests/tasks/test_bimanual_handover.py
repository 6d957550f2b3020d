"""The ALOHA handover: the touch-confirmed release, the success predicate, the reward."""

import numpy as np
import pytest

import tacbench


def _expert(sensor="none", seed=0):
    env = tacbench.make("bimanual_handover", sensor=sensor, observe_rgb=False)
    env.reset(seed=seed)
    steps = []
    for _ in range(env.max_episode_steps):
        a = env.expert_action()
        phase = env.task.expert_phase
        _, r, _, _, info = env.step(a)
        steps.append((phase, a, r, info))
        if info["success"]:
            break
    return env, steps


def test_the_left_hand_lets_go_only_after_the_right_one_feels_the_bar():
    env, steps = _expert("flexitac")
    assert steps[-1][3]["success"]
    grasped = [i for i, (_, _, _, info) in enumerate(steps) if info["left_holds"]]
    opened = next(i for i in range(grasped[0], len(steps)) if steps[i][1][6] < 0)  # left opens
    # The receiving pads held the bar for SQUEEZE_STEPS settled steps before that.
    held = [steps[i][3]["right_holds"] for i in range(opened - env.task.SQUEEZE_STEPS, opened)]
    assert all(held)
    assert not any(info["right_holds"] for _, _, _, info in steps[: grasped[0]])
    env.close()


def test_success_needs_the_left_hand_off_the_bar():
    env, steps = _expert()
    for _, _, r, info in steps:
        if info["left_touches"]:
            assert not info["success_now"] and r < 5.0
    assert steps[-1][2] == 5.0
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

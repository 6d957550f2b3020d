import numpy as np
import pytest

import tacbench


def run_expert(env, seed):
    env.reset(seed=seed)
    rewards, info = [], {}
    for _ in range(env.max_episode_steps):
        _, r, term, trunc, info = env.step(env.expert_action())
        rewards.append(r)
        if term or trunc or info["sim_unstable"]:
            break
    return info, np.array(rewards)


def _spearman(x):
    ranks = np.argsort(np.argsort(x, kind="stable"), kind="stable")
    t = np.arange(len(x))
    return np.corrcoef(ranks, t)[0, 1]


def test_expert_succeeds_and_reward_rises():
    env = tacbench.make("stack_cube", observe_rgb=False)
    info, rewards = run_expert(env, seed=0)
    assert info["success"] and info["success_ever"]
    assert _spearman(rewards) > 0.8
    assert rewards[-1] == 6.0


def test_success_needs_hold_time():
    env = tacbench.make("stack_cube", observe_rgb=False)
    env.reset(seed=0)
    first_now = first_held = None
    for t in range(env.max_episode_steps):
        _, _, _, _, info = env.step(env.expert_action())
        if info["success_now"] and first_now is None:
            first_now = t
        if info["success"] and first_held is None:
            first_held = t
            break
    assert first_now is not None and first_held - first_now == 10  # t0 ... t0 + 0.5 s at 20 Hz


def test_reset_distribution_within_documented_ranges():
    env = tacbench.make("stack_cube", observe_rgb=False)
    task = env.task
    for seed in range(20):
        env.reset(seed=seed)
        d = env.world.data
        for body in (task._pick_body, task._base_body):
            x, y, z = d.xpos[body]
            assert task.X_RANGE[0] <= x <= task.X_RANGE[1] and task.Y_RANGE[0] <= y <= task.Y_RANGE[1]
        assert np.linalg.norm(d.xpos[task._pick_body][:2] - d.xpos[task._base_body][:2]) >= task.MIN_SEPARATION


def test_doing_nothing_fails():
    env = tacbench.make("stack_cube", observe_rgb=False, max_episode_steps=30)
    env.reset(seed=0)
    for _ in range(30):
        _, _, _, trunc, info = env.step(np.zeros(7))
    assert trunc and not info["success_ever"]


@pytest.mark.slow
def test_expert_success_rate_50_seeds():
    env = tacbench.make("stack_cube", observe_rgb=False)
    successes = sum(run_expert(env, seed)[0]["success"] for seed in range(50))
    assert successes >= 45, f"expert succeeded on {successes}/50 seeds"

import numpy as np
from taskutil import hold_delay, run_expert, spearman_with_time

import tacbench
from tacbench.sim.transforms import quat_yaw


def test_expert_succeeds_and_reward_rises():
    env = tacbench.make("stack_cube", observe_rgb=False)
    run = run_expert(env, seed=0)
    info, rewards = run.info, run.rewards
    assert info["success"] and info["success_ever"]
    assert spearman_with_time(rewards) > 0.8
    assert rewards[-1] == 6.0


def test_success_needs_hold_time():
    assert hold_delay(tacbench.make("stack_cube", observe_rgb=False)) == 10  # t0 ... t0 + 0.5 s at 20 Hz


def test_reset_distribution_within_documented_ranges():
    env = tacbench.make("stack_cube", observe_rgb=False)
    task = env.task
    for seed in range(20):
        env.reset(seed=seed)
        truth = task.privileged_state(env.world)
        for name in ("pick", "base"):
            x, y, z = truth[f"{name}_pos"]
            assert task.X_RANGE[0] <= x <= task.X_RANGE[1] and task.Y_RANGE[0] <= y <= task.Y_RANGE[1]
            assert task.YAW_RANGE[0] - 1e-9 <= quat_yaw(truth[f"{name}_quat"]) <= task.YAW_RANGE[1] + 1e-9
        assert np.linalg.norm(truth["pick_pos"][:2] - truth["base_pos"][:2]) >= task.MIN_SEPARATION


def test_doing_nothing_fails():
    env = tacbench.make("stack_cube", observe_rgb=False, max_episode_steps=30)
    env.reset(seed=0)
    for _ in range(30):
        _, _, _, trunc, info = env.step(np.zeros(7))
    assert trunc and not info["success_ever"]

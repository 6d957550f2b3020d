"""End to end on a real task: collect, train a few smoke steps, act in the env (slow)."""

import numpy as np
import pytest


@pytest.mark.slow
def test_collect_train_act_in_env(tmp_path):
    pytest.importorskip("zarr")
    import tacbench
    from tacbench.data import CollectConfig, collect
    from tacbench.policies.recipe import smoke
    from tacbench.policies.runner import PolicyRunner, RunnerConfig
    from tacbench.policies.train import run

    opts = (("camera_size", (64, 64)),)
    collect(CollectConfig(task="stack_cube", sensor="flexitac", episodes=2, workers=1, out=str(tmp_path / "ds"),
                          progress=False, env_options=opts))
    summary = run(smoke("cma", data=str(tmp_path / "ds"), out=str(tmp_path / "run"), steps=3, batch_size=8,
                        progress=False))
    runner = PolicyRunner.from_run(summary["run"], RunnerConfig(n_action_steps=4))
    env = tacbench.make("stack_cube", sensor="flexitac", camera_size=(64, 64))
    obs, _ = env.reset(seed=0)
    for _ in range(6):
        action = runner.act(obs)
        assert action.shape == env.action_space.shape and np.all(np.isfinite(action))
        obs, *_ = env.step(np.clip(action, env.action_space.low, env.action_space.high))
    assert runner.chunks == 2
    env.close()

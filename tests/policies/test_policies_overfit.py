"""Prove the pipeline on the smallest case that must work (slow, about 6-10 minutes on a 2-core
CPU): one stack_cube demonstration, a policy trained on it alone, replayed closed loop from that
demonstration's initial state, must succeed.

It fails if either decoding defect comes back: a constant action dimension (roll, pitch) must
decode to exactly its constant at every step, and the gripper to exactly one of its two values
(binary with hysteresis); and without them the hand tilts or drops the cube."""

import numpy as np
import pytest


@pytest.mark.slow
def test_one_demonstration_overfit_succeeds_closed_loop(tmp_path):
    pytest.importorskip("zarr")
    import torch

    import tacbench
    from tacbench.data import CollectConfig, EpisodeStore, collect
    from tacbench.policies.recipe import cpu
    from tacbench.policies.runner import PolicyRunner
    from tacbench.policies.train import run

    torch.set_num_threads(1)
    opts = (("obs_state", True), ("observe_rgb", False))
    collect(CollectConfig(task="stack_cube", sensor="none", episodes=1, workers=1, out=str(tmp_path / "ds"),
                          progress=False, env_options=opts))
    rec = EpisodeStore.open(tmp_path / "ds").episodes()[0]
    demo = EpisodeStore.open(tmp_path / "ds").read_episode(rec)
    assert np.abs(demo["action"][:, 3:5]).max() < 1e-9 and set(np.unique(demo["action"][:, 6])) == {-1.0, 1.0}
    run(cpu("transformer", data=str(tmp_path / "ds"), out=str(tmp_path / "run"), progress=False, steps=3000))
    runner = PolicyRunner.from_run(str(tmp_path / "run"))  # the preset's receding horizon
    env = tacbench.make("stack_cube", sensor="none", terminate_on_success=True, **dict(opts))
    obs, info = env.reset(seed=rec.seed)
    actions = []
    for _ in range(2 * rec.length):
        actions.append(runner.act(obs))
        obs, _, terminated, truncated, info = env.step(np.clip(actions[-1], -1, 1))
        if terminated or truncated:
            break
    actions = np.array(actions)
    assert np.abs(actions[:, 3:5]).max() < 1e-9  # roll and pitch: the demonstrations' constant (0 to 1e-15)
    assert set(np.unique(actions[:, 6])) <= {-1.0, 1.0}  # binary gripper
    assert info["success"], f"no held success after {len(actions)} steps (demonstration: {rec.length})"

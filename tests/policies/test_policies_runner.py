"""The env-facing runner: dataset-consistent preprocessing and receding-horizon execution."""

import numpy as np
import pytest
import torch
from conftest import tiny_config

from tacbench.data.store import EpisodeStore
from tacbench.policies.checkpoint import load_policy
from tacbench.policies.runner import PolicyRunner, RunnerConfig, corrupt_obs
from tacbench.policies.train import TrainConfig, _dataset, run


@pytest.fixture(scope="module")
def tiny_run(tiny_store, tmp_path_factory):
    cfg = TrainConfig(policy="early_fusion", policy_cfg=tiny_config("early_fusion"), data=str(tiny_store),
                      out=str(tmp_path_factory.mktemp("run") / "r"), steps=3, batch_size=8, action_horizon=8,
                      progress=False)
    return run(cfg)["run"]


def _env_frames(store_path, episode=0):
    store = EpisodeStore.open(store_path)
    rec = store.episodes()[episode]
    data = store.read_episode(rec)
    keys = ["rgb", "tactile_left", "tactile_right", "proprio"]
    return [{k: data[k][t] for k in keys} for t in range(rec.length)]


def test_first_action_matches_the_policy_on_the_dataset_window(tiny_store, tiny_run):
    policy, info = load_policy(tiny_run)
    ds = _dataset(info["train_cfg"])
    item = ds[0]  # episode 0, t = 0: history padded with the first frame, as the runner does
    obs = {k: v[None] for k, v in item["obs"].items()}
    chunk = policy.sample(obs, generator=torch.Generator().manual_seed(5))[0].numpy()
    expect = info["normalizer"].unnormalize("action", chunk)[-info["spec"].action_offset]
    runner = PolicyRunner.from_run(tiny_run, RunnerConfig(n_action_steps=4, seed=5, gripper_dim=None))
    got = runner.act(_env_frames(tiny_store)[0])
    np.testing.assert_allclose(got, expect, rtol=1e-5, atol=1e-5)


def test_receding_horizon_resamples_every_n_action_steps(tiny_store, tiny_run):
    frames = _env_frames(tiny_store)
    runner = PolicyRunner.from_run(tiny_run, RunnerConfig(n_action_steps=3, seed=0))
    actions = [runner.act(f) for f in frames[:7]]
    assert runner.chunks == 3 and all(a.shape == (7,) and a.dtype == np.float32 for a in actions)
    runner.reset()
    again = [runner.act(f) for f in frames[:7]]
    assert all(np.array_equal(a, b) for a, b in zip(actions, again))  # seeded


def test_runner_rejects_too_long_execution_and_missing_keys(tiny_store, tiny_run):
    with pytest.raises(ValueError, match="n_action_steps"):
        PolicyRunner.from_run(tiny_run, RunnerConfig(n_action_steps=8))  # Ta=8, offset -1: 7 future steps
    runner = PolicyRunner.from_run(tiny_run, RunnerConfig(n_action_steps=4))
    frame = dict(_env_frames(tiny_store)[0])
    del frame["tactile_right"]
    with pytest.raises(KeyError, match="tactile_right"):
        runner.act(frame)


def test_corruption_zeroes_only_the_named_stream(tiny_run):
    _, info = load_policy(tiny_run)
    spec = info["spec"]
    obs = {k: torch.rand(1, 2, *f.shape) + 0.1 for k, f in spec.obs.items()}
    out = corrupt_obs(obs, spec, {"touch": "zero"})
    assert torch.all(out["tactile_left"] == 0) and torch.all(out["tactile_right"] == 0)
    assert torch.equal(out["rgb"], obs["rgb"]) and torch.equal(out["proprio"], obs["proprio"])
    runner = PolicyRunner.from_run(tiny_run, RunnerConfig(n_action_steps=4, corrupt=(("touch", "zero"),)))
    assert runner.act({k: np.zeros(f.stored_shape, np.float32 if f.kind != "image" else np.uint8)
                       for k, f in spec.obs.items()}).shape == (7,)


def test_the_runs_receding_horizon_is_the_default(tiny_store, tmp_path):
    """TrainConfig.n_action_steps (set per preset) is what from_run executes unless overridden;
    capped at the chunk's future part (Ta=8, offset -1: 7)."""
    for chosen, expect in ((3, 3), (15, 7)):
        cfg = TrainConfig(policy="transformer", policy_cfg=tiny_config("transformer"), data=str(tiny_store),
                          out=str(tmp_path / f"r{chosen}"), steps=1, batch_size=4, action_horizon=8,
                          progress=False, n_action_steps=chosen)
        run(cfg)
        assert PolicyRunner.from_run(cfg.out).cfg.n_action_steps == expect
        assert PolicyRunner.from_run(cfg.out, RunnerConfig(n_action_steps=2)).cfg.n_action_steps == 2

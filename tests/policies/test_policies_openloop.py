"""Open loop: a policy trained on a tiny store reproduces the stored action chunks.

The tiny store's actions are a smooth function of proprio (dims 0-2), zero (dims 3-5) and a
0/1 gripper switching half-way (dim 6). After a short training, the chunks sampled at the
dataset's own windows must match the stored chunks within a stated normalised error, far below
an untrained policy's; decoded, the constant dimensions are exact and the gripper is binary and
mostly right."""

import dataclasses

import numpy as np
import torch
from conftest import tiny_config

from tacbench.policies.checkpoint import load_policy
from tacbench.policies.runner import PolicyRunner, RunnerConfig
from tacbench.policies.train import TrainConfig, _dataset, run

MAX_SMOOTH_ERROR = 0.2  # mean |sampled - stored| over dims 0-2, normalised actions in [-1, 1]
MAX_GRIPPER_MISMATCH = 0.25  # fraction of chunk steps whose decoded gripper differs from the data


def _errors(run_dir, windows=24):
    policy, info = load_policy(run_dir)
    ds = _dataset(info["train_cfg"])
    runner = PolicyRunner(policy, info["spec"], info["normalizer"], RunnerConfig(n_action_steps=2))
    g = torch.Generator().manual_seed(0)
    smooth, mismatch, const = [], [], []
    for i in np.linspace(0, len(ds) - 1, windows).astype(int):
        item = ds[int(i)]
        obs = {k: v[None] for k, v in item["obs"].items()}
        chunk = policy.sample(obs, generator=g)[0]
        keep = ~item["action_is_pad"].numpy()
        smooth.append((chunk - item["action"]).abs()[keep][:, :3].mean().item())
        runner.reset()
        decoded = runner.decode(chunk.numpy())[keep]
        stored = info["normalizer"].unnormalize("action", item["action"].numpy())[keep]
        mismatch.append(float((decoded[:, 6] != stored[:, 6]).mean()))
        const.append(np.abs(decoded[:, 3:6]).max())
        assert set(np.unique(decoded[:, 6])) <= {0.0, 1.0}
    return float(np.mean(smooth)), float(np.mean(mismatch)), float(np.max(const))


def test_trained_policy_reproduces_stored_chunks(tiny_store, tmp_path):
    pc = tiny_config("transformer", modalities=("proprio",), train_steps=50, infer_steps=10)
    pc = dataclasses.replace(pc, encoder=dataclasses.replace(pc.encoder, d=32))
    base = dict(policy="transformer", policy_cfg=pc, data=str(tiny_store), batch_size=16, lr=3e-3, warmup_steps=20,
                ema_decay=0.9, action_horizon=8, progress=False, checkpoint_every=10_000, seed=0)
    run(TrainConfig(out=str(tmp_path / "t"), steps=600, **base))
    run(TrainConfig(out=str(tmp_path / "u"), steps=1, **base))
    err, mismatch, const = _errors(tmp_path / "t")
    err0, mismatch0, _ = _errors(tmp_path / "u")
    print(f"smooth error {err:.3f} (untrained {err0:.3f}), gripper mismatch {mismatch:.3f} (untrained {mismatch0:.3f})")
    assert const == 0.0
    assert err < MAX_SMOOTH_ERROR and err < 0.3 * err0, (err, err0)
    assert mismatch < MAX_GRIPPER_MISMATCH and mismatch < mismatch0, (mismatch, mismatch0)

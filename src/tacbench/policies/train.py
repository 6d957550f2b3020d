"""One trainer for every policy architecture: ``run(TrainConfig)`` / ``tacbench train``.

The configuration and its presets are :mod:`tacbench.policies.recipe`'s; the loop (AdamW,
warm-up and cosine decay, EMA, exact resume, DDP under torchrun, loss log and plot) is
:func:`tacbench.training.loop.fit`'s. What is the policy trainer's own: the dataset (windows of
the store, images resized to the recipe's sizes) and the loss (the policy's diffusion loss, its
noise drawn from the checkpointed generator for the global batch, so N data-parallel processes
train the same weights as one, up to float summation order).

A run directory holds::

    RUN/config.json                    train config, policy config, feature spec, normaliser
    RUN/loss.csv                       step, loss, lr, grad_norm, steps_per_s
    RUN/loss.png                       when matplotlib is installed
    RUN/checkpoints/step_0000100/      model.safetensors, ema.safetensors, state.pt
    RUN/checkpoints/latest             name of the newest complete checkpoint

Several GPUs (or CPU processes): ``torchrun --nproc-per-node N -m tacbench train ...``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from tacbench._deps import require
from tacbench.policies.recipe import RESUMABLE, TrainConfig, config_to_dict
from tacbench.policies.registry import get_policy, make_policy
from tacbench.training.checkpoint import CheckpointError, latest_checkpoint, load_weights
from tacbench.training.loop import fit, setup

torch = require("torch", "policy training")


def _resolved(cfg: TrainConfig) -> TrainConfig:
    if cfg.policy_cfg is None:
        cfg = dataclasses.replace(cfg, policy_cfg=get_policy(cfg.policy).config_cls())
    return cfg


class _Loss(torch.nn.Module):
    """The policy's loss as ``forward`` (what DDP wraps)."""

    def __init__(self, policy: torch.nn.Module):
        super().__init__()
        self.policy = policy

    def forward(self, batch, generator, shard):
        return self.policy.loss(batch, generator=generator, shard=shard)


def _dataset(cfg: TrainConfig):
    from tacbench.data.dataset import DatasetConfig, WindowDataset, training_resize
    from tacbench.data.store import EpisodeStore
    from tacbench.tasks import require_platform

    store = EpisodeStore.open(cfg.data)
    # The runner decodes the Panda's one gripper command (RunnerConfig.gripper_dim).
    require_platform(store.task, "panda", "policy training", registered_only=True)
    resize = training_resize(store, cfg.camera_size, cfg.tactile_size)
    return WindowDataset(DatasetConfig(path=cfg.data, obs_horizon=cfg.obs_horizon, action_horizon=cfg.action_horizon,
                                       resize=resize, episodes=cfg.episodes, normalize=True))


def run(cfg: TrainConfig) -> dict[str, Any]:
    """Train (or resume) one policy; returns a summary (steps, last losses, steps/s, paths)."""
    cfg = _resolved(cfg)
    if not cfg.data or not cfg.out:
        raise ValueError("TrainConfig needs data (an episode store) and out (a run directory)")
    env = setup(cfg.device, cfg.batch_size)
    ds = _dataset(cfg)
    spec, normalizer = ds.feature_spec, ds.normalizer

    torch.manual_seed(cfg.seed)
    policy = make_policy(cfg.policy, spec, cfg.policy_cfg, normalizer).to(env.device)
    if cfg.init_from:
        src = latest_checkpoint(cfg.init_from)
        if src is None:
            raise CheckpointError(f"init_from {cfg.init_from} has no checkpoint")
        load_weights(policy, src / "ema.safetensors", strict=False)
    info = {"train": config_to_dict(cfg), "policy": cfg.policy, "feature_spec": spec.to_dict(),
            "normalizer": normalizer.to_dict(), "dataset": {"path": str(cfg.data), "samples": len(ds),
                                                            "episodes": len(ds.records)}}
    from tacbench.data.dataset import default_collate

    summary = fit(cfg, env, policy, _Loss(policy), ds, default_collate, info, RESUMABLE, f"train {cfg.policy}",
                  "denoising MSE", params=policy.trainable_parameters())
    return {**summary, "policy": cfg.policy, "preset": cfg.preset}

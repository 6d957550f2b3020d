"""Loading a trained policy from its run directory (``tacbench eval``, the runner, the world-model
protocol). The checkpoint files themselves are :mod:`tacbench.training.checkpoint`'s."""

from __future__ import annotations

from pathlib import Path

from tacbench.data.features import FeatureSpec
from tacbench.data.stats import Normalizer
from tacbench.policies.recipe import config_from_dict
from tacbench.policies.registry import make_policy
from tacbench.training.checkpoint import CheckpointError, checkpoint_dir, latest_checkpoint, load_weights, read_json
from tacbench.training.loop import CONFIG_FILE, resolve_device


def load_policy(run: str | Path, ema: bool = True, device: str = "cpu", checkpoint: str | None = None):
    """(policy in eval mode, run info {"train_cfg", "spec", "normalizer", "step"}) from a run
    directory: the latest checkpoint (or ``checkpoint``, a directory name), EMA weights unless
    ``ema=False``."""
    run = Path(run)
    info = read_json(run / CONFIG_FILE, "the run's configuration")
    try:
        cfg = config_from_dict(info["train"])
        spec = FeatureSpec.from_dict(info["feature_spec"])
        normalizer = Normalizer.from_dict(info["normalizer"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{run / CONFIG_FILE}: not a policy run configuration "
                              f"({type(exc).__name__}: {exc})") from exc
    path = checkpoint_dir(run, checkpoint) if checkpoint else latest_checkpoint(run)
    if path is None:
        raise CheckpointError(f"{run} has no checkpoint yet")
    policy = make_policy(cfg.policy, spec, cfg.policy_cfg, normalizer)
    load_weights(policy, path / ("ema.safetensors" if ema else "model.safetensors"))
    step = int(path.name.split("_")[-1])
    return policy.to(resolve_device(device)).eval(), {"train_cfg": cfg, "spec": spec, "normalizer": normalizer,
                                                      "step": step}

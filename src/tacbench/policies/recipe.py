"""The policy training recipe: ``TrainConfig`` and its presets (``smoke``, ``cpu``, ``paper``),
and the configuration's JSON form (``config.json`` of a run)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from tacbench.policies.config import EncoderConfig, PolicyConfig, from_dict, to_dict
from tacbench.policies.registry import get_policy

# Fields that may change when a run is resumed (they do not change what is computed, or, for
# `steps`, extend the run: the cosine schedule is stretched to the new length).
RESUMABLE = {"steps", "stop_at", "progress", "num_workers", "device", "checkpoint_every", "log_every", "out",
             "n_action_steps", "threads"}


@dataclass(frozen=True)
class TrainConfig:
    """Attributes:
        policy: registry name of the architecture.
        policy_cfg: the architecture's frozen config (default: its defaults).
        data: episode store directory.
        out: run directory (created; resumed when it holds a checkpoint).
        preset: name of the preset this config came from (recorded only).
        steps: optimisation steps (the cosine schedule spans them).
        stop_at: stop after this step without changing the schedule (None: at ``steps``).
        batch_size: samples per step.
        lr: peak learning rate.
        weight_decay: AdamW weight decay.
        warmup_steps: linear warm-up steps.
        ema_decay: EMA decay (ramped up as (1 + k) / (10 + k) early on).
        grad_clip: max gradient norm.
        seed: seeds the weights, the batch order and the diffusion noise.
        obs_horizon: observation frames per sample (To).
        action_horizon: action chunk length (Ta).
        camera_size: (h, w) training resolution of camera images (None: as stored).
        tactile_size: (h, w) training resolution of optical tactile images (None: as stored).
        episodes: store episode positions to train on (None: all successful ones).
        num_workers: DataLoader worker processes.
        device: ``auto`` (CUDA when available), ``cpu`` or ``cuda[:i]``.
        threads: torch intra-op threads of this process (default 1: on CPU, run one job per core
            side by side rather than one job with several threads: on a 2-core AMD EPYC one job
            alone was 1.3x faster with two threads, but two jobs side by side were 5.1x slower
            each with torch's default than with one thread; benchmarks/bench_threads.py).
            ``None``: torch's default (one per core).
        checkpoint_every: steps between checkpoints (and one at the end).
        log_every: steps between loss.csv rows.
        progress: show a tqdm bar with the loss and steps/s.
        init_from: run directory whose final weights initialise the model (matching names only),
            e.g. CP experts trained before retraining only the router.
        n_action_steps: actions executed per sampled chunk when the run is evaluated (the
            receding horizon ``tacbench eval`` and ``PolicyRunner.from_run`` use by default;
            not used in training). Each preset sets it from measured closed-loop results.
    """

    policy: str = "early_fusion"
    policy_cfg: PolicyConfig | None = None
    data: str = ""
    out: str = ""
    preset: str = "custom"
    steps: int = 1000
    stop_at: int | None = None
    batch_size: int = 64
    lr: float = 1e-4
    weight_decay: float = 1e-6
    warmup_steps: int = 100
    ema_decay: float = 0.995
    grad_clip: float = 1.0
    seed: int = 0
    obs_horizon: int = 2
    action_horizon: int = 16
    camera_size: tuple[int, int] | None = None
    tactile_size: tuple[int, int] | None = None
    episodes: tuple[int, ...] | None = None
    num_workers: int = 0
    device: str = "auto"
    threads: int | None = 1
    checkpoint_every: int = 500
    log_every: int = 10
    progress: bool = True
    init_from: str = ""
    n_action_steps: int = 8


def _policy_cfg(policy: str, encoder: EncoderConfig, down_dims: tuple[int, ...], n_layers: int, **kw) -> PolicyConfig:
    base = get_policy(policy).config_cls()
    return dataclasses.replace(base, encoder=encoder, down_dims=down_dims, n_layers=n_layers, **kw)


def smoke(policy: str = "early_fusion", data: str = "", out: str = "", **overrides) -> TrainConfig:
    """Learns something on a CPU in minutes (benchmarks/RESULTS.md, "Policies"): 1/8-width ResNet-18 encoders, 32x32
    camera, 24x32 optical tactile, a 32-64-128 UNet (2-layer transformers), batch 64."""
    enc = EncoderConfig(d=64, base_channels=8, blocks=(2, 2, 2, 2), groups=8, token_grid=2, map_channels=16)
    cfg = TrainConfig(policy=policy, policy_cfg=_policy_cfg(policy, enc, (32, 64, 128), 2, infer_steps=10),
                      data=data, out=out, preset="smoke", steps=2000, batch_size=64, lr=3e-4, warmup_steps=100,
                      ema_decay=0.99, camera_size=(32, 32), tactile_size=(24, 32), checkpoint_every=500)
    return dataclasses.replace(cfg, **overrides)


def paper(policy: str = "early_fusion", data: str = "", out: str = "", **overrides) -> TrainConfig:
    """Full resolution and standard sizes (a GPU job): full-width ResNet-18 encoders (d=256),
    the standard Diffusion Policy UNet (256-512-1024), 6-layer transformers, 100 DDPM / 10 DDIM
    steps, batch 64, 100k steps."""
    enc = EncoderConfig(d=256, base_channels=64, blocks=(2, 2, 2, 2), groups=8, token_grid=4, map_channels=32)
    cfg = TrainConfig(policy=policy, policy_cfg=_policy_cfg(policy, enc, (256, 512, 1024), 6, n_heads=8,
                                                            step_embed=128, infer_steps=10),
                      data=data, out=out, preset="paper", steps=100_000, batch_size=64, lr=1e-4,
                      warmup_steps=500, ema_decay=0.9999, camera_size=None, tactile_size=None,
                      checkpoint_every=5000, log_every=50, num_workers=4)
    return dataclasses.replace(cfg, **overrides)


CPU_STEPS = {"transformer": 6000}  # the cpu preset's steps where not 3000 (see cpu())


def cpu(policy: str = "early_fusion", data: str = "", out: str = "", **overrides) -> TrainConfig:
    """The CPU recipe (benchmarks/RESULTS.md, "CPU recipe"): for stores collected with the
    visible state and touch and without the camera (``--env-option obs_state=True --env-option
    observe_rgb=False --action-noise 0.1``), so the policy conditions on state + proprio + touch
    and the touch ablation (``--modalities proprio``) isolates touch exactly. Small encoders
    (d=64, 16-channel pressure-map encoder), a 32-64-128 UNet (2-layer transformers), batch 64,
    lr 1e-3, and a denoiser that predicts the clean action chunk (``prediction="sample"``: with
    the noise as target, the same data and budget gave 0/20 closed loop where x0 gave 16/20;
    benchmarks/RESULTS.md, "Why the policies failed").

    Steps per architecture: 6000 for ``transformer``, 3000 for the UNet and
    mixture-of-transformer architectures, whose steps cost more, so that one run stays within
    30 minutes on a 2-core CPU with two runs side by side. The counts were chosen on stack_cube
    with the earlier, faster finger drive (RESULTS.md at commit 85e5f9d); what they give today,
    and each cell's training steps/s, is Table 2's (``tacbench table2 report``, from
    ``benchmarks/results/table2``)."""
    enc = EncoderConfig(d=64, base_channels=8, blocks=(1, 1), groups=8, token_grid=2, map_channels=16)
    cfg = TrainConfig(policy=policy, policy_cfg=_policy_cfg(policy, enc, (32, 64, 128), 2, infer_steps=10,
                                                            prediction="sample"),
                      data=data, out=out, preset="cpu", steps=CPU_STEPS.get(policy, 3000), batch_size=64, lr=1e-3,
                      warmup_steps=200, ema_decay=0.995, camera_size=(32, 32), tactile_size=(24, 32),
                      checkpoint_every=1000, n_action_steps=8)
    return dataclasses.replace(cfg, **overrides)


PRESETS = {"smoke": smoke, "cpu": cpu, "paper": paper}


# --- serialisation -------------------------------------------------------------------------------
def config_to_dict(cfg: TrainConfig) -> dict[str, Any]:
    return to_dict(cfg)


def config_from_dict(d: dict[str, Any]) -> TrainConfig:
    d = dict(d)
    pc = d.pop("policy_cfg", None)
    cfg = from_dict(TrainConfig, d)
    if pc is not None:
        cfg = dataclasses.replace(cfg, policy_cfg=from_dict(get_policy(cfg.policy).config_cls, pc))
    return cfg

"""One trainer for every policy architecture: ``run(TrainConfig)`` / ``tacbench train``.

AdamW, linear warm-up then cosine decay, EMA weights, gradient clipping, seeded and resumable
exactly: the batch order is a function of (seed, step), the diffusion noise comes from one
generator whose state is checkpointed, and the optimiser, schedule and EMA are restored.

A run directory holds::

    RUN/config.json                    train config, policy config, feature spec, normaliser
    RUN/loss.csv                       step, loss, lr, grad_norm, steps_per_s
    RUN/loss.png                       when matplotlib is installed
    RUN/checkpoints/step_0000100/      model.safetensors, ema.safetensors, state.pt
    RUN/checkpoints/latest             name of the newest complete checkpoint

Checkpoint files are written and read by :mod:`tacbench.policies.checkpoint`.

Several GPUs (or CPU processes): ``torchrun --nproc-per-node N -m tacbench train ...``.
Under torchrun (``WORLD_SIZE`` > 1) the run is data-parallel with PyTorch DDP (NCCL on CUDA,
Gloo on CPU): ``batch_size`` is the global batch, split in equal slices over the ranks; every
rank draws the same diffusion noise for the global batch (``shard`` in the policy's loss), so N
processes train the same weights as one process (up to float summation order), a run resumes
under any number of processes, and only rank 0 writes the run directory.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import math
import os
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tacbench._deps import require
from tacbench.data.features import FeatureSpec
from tacbench.data.stats import Normalizer
from tacbench.policies.checkpoint import (
    CheckpointError,
    checkpoint_dir,
    latest_checkpoint,
    load_state,
    load_weights,
    read_json,
    save_checkpoint,
    save_weights,
)
from tacbench.policies.config import EncoderConfig, PolicyConfig, from_dict, to_dict
from tacbench.policies.registry import get_policy, make_policy

torch = require("torch", "policy training")

CONFIG_FILE = "config.json"
# Fields that may change when a run is resumed (they do not change what is computed, or, for
# `steps`, extend the run: the cosine schedule is stretched to the new length).
_RESUMABLE = {"steps", "stop_at", "progress", "num_workers", "device", "checkpoint_every", "log_every", "out",
              "n_action_steps"}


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
    checkpoint_every: int = 500
    log_every: int = 10
    progress: bool = True
    init_from: str = ""
    n_action_steps: int = 8


def _policy_cfg(policy: str, encoder: EncoderConfig, down_dims: tuple[int, ...], n_layers: int, **kw) -> PolicyConfig:
    base = get_policy(policy).config_cls()
    return dataclasses.replace(base, encoder=encoder, down_dims=down_dims, n_layers=n_layers, **kw)


def smoke(policy: str = "early_fusion", data: str = "", out: str = "", **overrides) -> TrainConfig:
    """Learns something on a CPU in minutes (DESIGN.md): 1/8-width ResNet-18 encoders, 32x32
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

    Steps per architecture keep one run within 30 minutes on a 2-core CPU with two runs side by
    side: 6000 for ``transformer`` (3.3 training steps/s), 3000 for the UNet and
    mixture-of-transformer architectures (early_fusion 2.2, cp 2.0, cma 1.9 steps/s; the runs'
    train logs, one thread each, on a shared 2-core AMD EPYC). Measured on stack_cube
    (benchmarks/RESULTS.md): at 3000 steps early_fusion 58%, cp 53%, cma 45%, transformer 28%;
    the transformer reaches 62% at 6000."""
    enc = EncoderConfig(d=64, base_channels=8, blocks=(1, 1), groups=8, token_grid=2, map_channels=16)
    cfg = TrainConfig(policy=policy, policy_cfg=_policy_cfg(policy, enc, (32, 64, 128), 2, infer_steps=10,
                                                            prediction="sample"),
                      data=data, out=out, preset="cpu", steps=CPU_STEPS.get(policy, 3000), batch_size=64, lr=1e-3, warmup_steps=200,
                      ema_decay=0.995, camera_size=(32, 32), tactile_size=(24, 32), checkpoint_every=1000,
                      n_action_steps=8)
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


def _resolved(cfg: TrainConfig) -> TrainConfig:
    if cfg.policy_cfg is None:
        cfg = dataclasses.replace(cfg, policy_cfg=get_policy(cfg.policy).config_cls())
    return cfg


def _distributed() -> tuple[int, int, int]:
    """(rank, world size, local rank) from torchrun's environment; joins the process group."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1, 0
    import torch.distributed as dist

    if not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0"))


class _Loss(torch.nn.Module):
    """The policy's loss as ``forward`` (what DDP wraps)."""

    def __init__(self, policy: torch.nn.Module):
        super().__init__()
        self.policy = policy

    def forward(self, batch, generator, shard):
        return self.policy.loss(batch, generator=generator, shard=shard)


def _device(name: str, local_rank: int = 0) -> torch.device:
    if name == "auto" and local_rank:
        return torch.device(f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def _dataset(cfg: TrainConfig):
    from tacbench.data.dataset import DatasetConfig, WindowDataset
    from tacbench.data.store import EpisodeStore

    store = EpisodeStore.open(cfg.data)
    from tacbench.data.features import kind_of, modality_of

    resize = {}
    for key in store.observation_keys:
        f = store.features[key]
        kind = kind_of(f["shape"], f["dtype"])
        if kind != "image":
            continue
        size = cfg.tactile_size if modality_of(key, f["source"], kind) == "tactile" else cfg.camera_size
        if size is not None:
            resize[key] = tuple(size)
    return WindowDataset(DatasetConfig(path=cfg.data, obs_horizon=cfg.obs_horizon, action_horizon=cfg.action_horizon,
                                       resize=resize, episodes=cfg.episodes, normalize=True))


def lr_factor(step: int, warmup: int, total: int) -> float:
    """Linear warm-up to 1 over ``warmup`` steps, then cosine decay to 0 at ``total``."""
    if step < warmup:
        return (step + 1) / warmup
    return 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warmup) / max(1, total - warmup))))


def batch_indices(n: int, batch_size: int, seed: int, step: int) -> list[int]:
    """Sample indices of ``step``: epoch e = step // (steps per epoch) is a permutation seeded by
    (seed, e), cut into batches (the last partial batch is dropped; a dataset smaller than one
    batch is repeated)."""
    per_epoch = max(1, n // batch_size)
    epoch, pos = divmod(step, per_epoch)
    g = torch.Generator().manual_seed(int(seed) * 1_000_003 + epoch)
    perm = torch.randperm(n, generator=g)
    if n < batch_size:
        perm = perm.repeat(math.ceil(batch_size / n))
    return perm[pos * batch_size : (pos + 1) * batch_size].tolist()


class _StepSampler:
    """Batches of steps [start, stop); under data parallelism, this rank's slice of each."""

    def __init__(self, n: int, cfg: TrainConfig, start: int, stop: int, rank: int = 0, world: int = 1):
        self.n, self.cfg, self.start, self.stop = n, cfg, start, stop
        self.rank, self.world = rank, world

    def __iter__(self):
        per = self.cfg.batch_size // self.world
        for s in range(self.start, self.stop):
            yield batch_indices(self.n, self.cfg.batch_size, self.cfg.seed, s)[self.rank * per : (self.rank + 1) * per]

    def __len__(self):
        return self.stop - self.start


def _to(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {"obs": {k: v.to(device, non_blocking=True) for k, v in batch["obs"].items()},
            "action": batch["action"].to(device, non_blocking=True)}


# --- checkpoints -----------------------------------------------------------------------------
def _save_checkpoint(run: Path, step: int, model, ema, opt, sched, gen) -> Path:
    def write(d: Path) -> None:
        save_weights(model, d / "model.safetensors")
        save_weights(ema, d / "ema.safetensors")
        torch.save({"step": step, "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                    "generator": gen.get_state()}, d / "state.pt")

    return save_checkpoint(run, step, write)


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
        raise CheckpointError(f"{run / CONFIG_FILE}: not a policy run configuration ({type(exc).__name__}: {exc})") from exc
    path = checkpoint_dir(run, checkpoint) if checkpoint else latest_checkpoint(run)
    if path is None:
        raise CheckpointError(f"{run} has no checkpoint yet")
    policy = make_policy(cfg.policy, spec, cfg.policy_cfg, normalizer)
    load_weights(policy, path / ("ema.safetensors" if ema else "model.safetensors"))
    step = int(path.name.split("_")[-1])
    return policy.to(_device(device)).eval(), {"train_cfg": cfg, "spec": spec, "normalizer": normalizer, "step": step}


# --- the loop --------------------------------------------------------------------------------
def _check_resume(run: Path, cfg: TrainConfig) -> None:
    old = read_json(run / CONFIG_FILE, "the run's configuration").get("train")
    if not isinstance(old, dict):
        raise CheckpointError(f"{run / CONFIG_FILE}: has no 'train' configuration")
    new = json.loads(json.dumps(config_to_dict(cfg)))
    diff = sorted(k for k in set(old) | set(new) if k not in _RESUMABLE and old.get(k) != new.get(k))
    if diff:
        raise ValueError(f"{run} holds a run with a different configuration ({', '.join(diff)}); "
                         "use another --out or the same settings")


def _write_plot(run: Path, rows: list[dict[str, float]]) -> bool:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([r["step"] for r in rows], [r["loss"] for r in rows])
    ax.set_xlabel("step")
    ax.set_ylabel("denoising MSE")
    ax.set_yscale("log")
    fig.tight_layout()
    fig.savefig(run / "loss.png", dpi=100)
    plt.close(fig)
    return True


def _read_csv(path: Path, upto: int) -> list[dict[str, float]]:
    """Rows logged up to step ``upto`` (a resumed run drops rows after its checkpoint)."""
    if not path.exists():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f) if int(float(r["step"])) <= upto]


def run(cfg: TrainConfig) -> dict[str, Any]:
    """Train (or resume) one policy; returns a summary (steps, last losses, steps/s, paths)."""
    cfg = _resolved(cfg)
    if not cfg.data or not cfg.out:
        raise ValueError("TrainConfig needs data (an episode store) and out (a run directory)")
    if cfg.steps < 1:
        raise ValueError(f"steps must be >= 1, got {cfg.steps}")
    stop = cfg.steps if cfg.stop_at is None else min(cfg.stop_at, cfg.steps)
    run_dir = Path(cfg.out)
    rank, world, local_rank = _distributed()
    if cfg.batch_size % world:
        raise ValueError(f"batch_size {cfg.batch_size} must divide evenly over {world} processes")
    lead = rank == 0
    device = _device(cfg.device, local_rank)
    if device.type == "cuda" and world > 1:
        torch.cuda.set_device(device)
    ds = _dataset(cfg)
    spec, normalizer = ds.feature_spec, ds.normalizer

    torch.manual_seed(cfg.seed)
    policy = make_policy(cfg.policy, spec, cfg.policy_cfg, normalizer).to(device)
    if cfg.init_from:
        src = latest_checkpoint(cfg.init_from)
        if src is None:
            raise CheckpointError(f"init_from {cfg.init_from} has no checkpoint")
        load_weights(policy, src / "ema.safetensors", strict=False)
    ema = copy.deepcopy(policy).requires_grad_(False).eval()
    params = policy.trainable_parameters()
    if not params:
        raise ValueError("the policy has no trainable parameters")
    opt = torch.optim.AdamW(params, lr=cfg.lr, betas=(0.95, 0.999), weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, cfg.warmup_steps, cfg.steps))
    gen = torch.Generator(device).manual_seed(cfg.seed)

    start = 0
    resume_from = latest_checkpoint(run_dir) if (run_dir / CONFIG_FILE).exists() else None
    if resume_from is not None:
        _check_resume(run_dir, cfg)
        load_weights(policy, resume_from / "model.safetensors")
        load_weights(ema, resume_from / "ema.safetensors")
        state = load_state(resume_from / "state.pt", device)
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        sched.lr_lambdas = [lambda s: lr_factor(s, cfg.warmup_steps, cfg.steps)]
        gen.set_state(state["generator"].cpu())
        start = int(state["step"])
    info = {"train": config_to_dict(cfg), "policy": cfg.policy, "feature_spec": spec.to_dict(),
            "normalizer": normalizer.to_dict(), "dataset": {"path": str(cfg.data), "samples": len(ds),
                                                            "episodes": len(ds.records)}}
    if lead:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / CONFIG_FILE).write_text(json.dumps(info, indent=2))
    loss_fn = _Loss(policy)
    if world > 1:
        import torch.distributed as dist

        loss_fn = torch.nn.parallel.DistributedDataParallel(
            loss_fn, device_ids=[device.index] if device.type == "cuda" else None, find_unused_parameters=True)

    rows = _read_csv(run_dir / "loss.csv", start)
    loader = torch.utils.data.DataLoader(ds, batch_sampler=_StepSampler(len(ds), cfg, start, stop, rank, world),
                                         num_workers=cfg.num_workers, collate_fn=_collate(),
                                         pin_memory=device.type == "cuda")
    bar = None
    if cfg.progress and lead:
        tqdm = require("tqdm", "the training progress bar").tqdm
        bar = tqdm(total=stop, initial=start, desc=f"train {cfg.policy}", unit="step", dynamic_ncols=True)
    t0, recent = time.perf_counter(), []
    step = start
    policy.train()
    for batch in loader:
        loss = loss_fn(_to(batch, device), gen, (rank, world))
        opt.zero_grad(set_to_none=True)
        loss.backward()  # (DDP averages the gradients over the ranks here)
        grad_norm = float(torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip))
        opt.step()
        sched.step()
        _ema_update(ema, policy, min(cfg.ema_decay, (1 + step) / (10 + step)))
        step += 1
        logged = loss.detach()
        if world > 1:
            dist.all_reduce(logged)
            logged = logged / world
        recent.append(float(logged))
        rate = (step - start) / max(time.perf_counter() - t0, 1e-9)
        if step % cfg.log_every == 0 or step == stop:
            rows.append({"step": step, "loss": sum(recent) / len(recent), "lr": sched.get_last_lr()[0],
                         "grad_norm": grad_norm, "steps_per_s": rate})
            recent = []
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{float(loss):.4f}", steps_s=f"{rate:.2f}")
        if lead and (step % cfg.checkpoint_every == 0 or step == stop):
            _save_checkpoint(run_dir, step, policy, ema, opt, sched, gen)
            _write_csv(run_dir / "loss.csv", rows)
    if bar is not None:
        bar.close()
    plotted = False
    if lead:
        if step == start and resume_from is None:
            _save_checkpoint(run_dir, step, policy, ema, opt, sched, gen)
        _write_csv(run_dir / "loss.csv", rows)
        plotted = _write_plot(run_dir, rows) if rows else False
    if world > 1:
        dist.barrier()  # the checkpoint is written before any rank returns
    wall = time.perf_counter() - t0
    return {"run": str(run_dir), "policy": cfg.policy, "preset": cfg.preset, "start_step": start, "step": step,
            "loss_first": rows[0]["loss"] if rows else None, "loss_last": rows[-1]["loss"] if rows else None,
            "steps_per_s": (step - start) / wall if wall > 0 and step > start else None, "wall_s": wall,
            "device": str(device), "plot": plotted, "world_size": world, "rank": rank,
            "parameters": sum(p.numel() for p in policy.parameters())}


def _collate():
    from tacbench.data.dataset import default_collate

    return default_collate


@torch.no_grad()
def _ema_update(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    for e, p in zip(ema.parameters(), model.parameters()):
        e.lerp_(p, 1.0 - decay)
    for e, b in zip(ema.buffers(), model.buffers()):
        e.copy_(b)


def _write_csv(path: Path, rows: list[dict[str, float]]) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["step", "loss", "lr", "grad_norm", "steps_per_s"])
        w.writeheader()
        for r in rows:
            w.writerow({**r, "step": int(r["step"])})
    os.replace(tmp, path)

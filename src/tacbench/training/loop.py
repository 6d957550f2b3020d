"""The training loop shared by the policy and the world-model trainers: ``fit``.

AdamW (betas 0.95, 0.999), linear warm-up then cosine decay, gradient clipping, EMA weights,
seeded and resumable exactly: the batch order is a function of (seed, step)
(:func:`batch_indices`), the loss's randomness comes from one generator whose state is
checkpointed, and the optimiser, schedule and EMA are restored. A resumed run must have the
same configuration except the fields a trainer declares resumable (``steps`` among them: the
cosine schedule is stretched to the new length).

Data parallelism: under torchrun (``WORLD_SIZE`` > 1) :func:`setup` joins the process group
(NCCL on CUDA, Gloo on CPU), the loss module is wrapped in DDP, ``batch_size`` is the global
batch split in equal slices over the ranks (:class:`StepSampler`), the logged loss is averaged
over ranks, and only rank 0 writes the run directory.

A run directory holds ``config.json`` (the trainer's ``info``, with the training configuration
under ``"train"``), ``loss.csv`` (step, loss, lr, grad_norm, steps_per_s), ``loss.png`` (when
matplotlib is installed), ``sessions.jsonl`` (one line per training session: the steps it ran,
wall time, steps/s, torch threads, device and machine) and the checkpoints of :mod:`tacbench.training.checkpoint`
(``model.safetensors``, ``ema.safetensors``, ``state.pt``).
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import time
import uuid
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tacbench._deps import require
from tacbench.training.checkpoint import (
    CheckpointError,
    latest_checkpoint,
    load_state,
    load_weights,
    read_json,
    save_checkpoint,
    save_weights,
)

torch = require("torch", "training")

CONFIG_FILE = "config.json"
SESSIONS_FILE = "sessions.jsonl"
BETAS = (0.95, 0.999)
LOG_FIELDS = ("step", "loss", "lr", "grad_norm", "steps_per_s")


@dataclass(frozen=True)
class Setup:
    """Where this process trains: its rank, the world size, its local rank and device."""

    rank: int
    world: int
    local_rank: int
    device: Any  # torch.device

    @property
    def lead(self) -> bool:
        return self.rank == 0


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``"auto"``: CUDA (this rank's GPU under torchrun) when available, else the CPU."""
    if name == "auto" and local_rank:
        return torch.device(f"cuda:{local_rank}" if torch.cuda.is_available() else "cpu")
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(name)


def setup(device: str, batch_size: int) -> Setup:
    """Join torchrun's process group if there is one and pick this rank's device."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = local = 0
    if world > 1:
        import torch.distributed as dist

        if not dist.is_initialized():
            dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
        rank, world, local = dist.get_rank(), dist.get_world_size(), int(os.environ.get("LOCAL_RANK", "0"))
    if batch_size % world:
        raise ValueError(f"batch_size {batch_size} must divide evenly over {world} processes")
    dev = resolve_device(device, local)
    if dev.type == "cuda" and world > 1:
        torch.cuda.set_device(dev)
    return Setup(rank, world, local, dev)


def set_threads(threads: int | None) -> int:
    """Set torch's intra-op thread count (``None``: leave torch's default, which is one thread
    per core and oversubscribes the cores when another job runs beside it: on a 2-core AMD EPYC
    two cpu-preset trainings side by side made 0.73 steps/s each with torch's default against
    3.7 with one thread each; benchmarks/bench_threads.py, RESULTS.md "Threads"). Returns the
    count in force."""
    if threads is not None:
        if threads < 1:
            raise ValueError(f"threads must be >= 1 or None, got {threads}")
        torch.set_num_threads(int(threads))
    return torch.get_num_threads()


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


class StepSampler:
    """Batches of steps [start, stop); under data parallelism, this rank's slice of each."""

    def __init__(self, n: int, batch_size: int, seed: int, start: int, stop: int, rank: int = 0, world: int = 1):
        self.n, self.batch_size, self.seed, self.start, self.stop = n, batch_size, seed, start, stop
        self.rank, self.world = rank, world

    def __iter__(self):
        per = self.batch_size // self.world
        for s in range(self.start, self.stop):
            yield batch_indices(self.n, self.batch_size, self.seed, s)[self.rank * per : (self.rank + 1) * per]

    def __len__(self):
        return self.stop - self.start


@torch.no_grad()
def ema_update(ema: torch.nn.Module, model: torch.nn.Module, decay: float) -> None:
    for e, p in zip(ema.parameters(), model.parameters()):
        e.lerp_(p, 1.0 - decay)
    for e, b in zip(ema.buffers(), model.buffers()):
        e.copy_(b)


def check_resume(run: Path, train: dict[str, Any], resumable: Iterable[str]) -> None:
    """Refuse to resume ``run`` with a configuration that differs outside ``resumable``."""
    old = read_json(run / CONFIG_FILE, "the run's configuration").get("train")
    if not isinstance(old, dict):
        raise CheckpointError(f"{run / CONFIG_FILE}: has no 'train' configuration")
    new = json.loads(json.dumps(train))
    keep = set(resumable)
    # The dataset may be named by a relative path once and an absolute one the next time.
    same_data = lambda a, b: isinstance(a, str) and isinstance(b, str) and os.path.realpath(a) == os.path.realpath(b)
    diff = sorted(k for k in set(old) | set(new) if k not in keep and old.get(k) != new.get(k)
                  and not (k == "data" and same_data(old.get(k), new.get(k))))
    if diff:
        raise ValueError(f"{run} holds a run with a different configuration ({', '.join(diff)}); "
                         "use another --out or the same settings")


def read_loss_log(path: Path, upto: int) -> list[dict[str, float]]:
    """Rows logged up to step ``upto`` (a resumed run drops rows after its checkpoint)."""
    if not path.exists():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f) if int(float(r["step"])) <= upto]


def write_loss_log(path: Path, rows: list[dict[str, float]]) -> None:
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(LOG_FIELDS))
        w.writeheader()
        for r in rows:
            w.writerow({**r, "step": int(r["step"])})
    os.replace(tmp, path)


def write_loss_plot(run: Path, rows: list[dict[str, float]], ylabel: str) -> bool:
    """``RUN/loss.png`` (log scale); False when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([r["step"] for r in rows], [r["loss"] for r in rows])
    ax.set_xlabel("step")
    ax.set_ylabel(ylabel)
    ax.set_yscale("log")
    fig.tight_layout()
    fig.savefig(run / "loss.png", dpi=100)
    plt.close(fig)
    return True


def _save(run: Path, step: int, model, ema, opt, sched, gen) -> Path:
    def write(d: Path) -> None:
        save_weights(model, d / "model.safetensors")
        save_weights(ema, d / "ema.safetensors")
        torch.save({"step": step, "optimizer": opt.state_dict(), "scheduler": sched.state_dict(),
                    "generator": gen.get_state()}, d / "state.pt")

    return save_checkpoint(run, step, write)


def _to(batch: dict[str, Any], device) -> dict[str, Any]:
    return {"obs": {k: v.to(device, non_blocking=True) for k, v in batch["obs"].items()},
            "action": batch["action"].to(device, non_blocking=True)}


def fit(cfg, env: Setup, model: torch.nn.Module, loss_module: torch.nn.Module, dataset, collate: Callable,
        info: dict[str, Any], resumable: Iterable[str], label: str, loss_label: str,
        params: list | None = None) -> dict[str, Any]:
    """Train ``model`` (or resume its run ``cfg.out``) and return a summary.

    ``cfg`` is the trainer's frozen config; ``fit`` reads its optimisation and bookkeeping
    fields (steps, stop_at, batch_size, lr, weight_decay, warmup_steps, ema_decay, grad_clip,
    seed, checkpoint_every, log_every, num_workers, progress, out, threads). ``loss_module(batch,
    generator, shard)`` returns the scalar loss of a batch (``shard``: (rank, world), so a loss
    that draws noise can draw it for the global batch); it wraps ``model``, whose weights (and
    an EMA copy) are checkpointed. ``info`` is written as ``config.json`` (``info["train"]``
    the configuration that a resume must match outside ``resumable``). ``params``: the
    parameters to optimise (default: all of ``model``'s)."""
    if cfg.steps < 1:
        raise ValueError(f"steps must be >= 1, got {cfg.steps}")
    stop = cfg.steps if cfg.stop_at is None else min(cfg.stop_at, cfg.steps)
    run_dir, device = Path(cfg.out), env.device
    threads = set_threads(getattr(cfg, "threads", None))
    ema = copy.deepcopy(model).requires_grad_(False).eval()
    params = list(model.parameters()) if params is None else params
    if not params:
        raise ValueError("the model has no trainable parameters")
    opt = torch.optim.AdamW(params, lr=cfg.lr, betas=BETAS, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, cfg.warmup_steps, cfg.steps))
    gen = torch.Generator(device).manual_seed(cfg.seed)

    start = 0
    resume_from = latest_checkpoint(run_dir) if (run_dir / CONFIG_FILE).exists() else None
    if resume_from is not None:
        check_resume(run_dir, info["train"], resumable)
        load_weights(model, resume_from / "model.safetensors")
        load_weights(ema, resume_from / "ema.safetensors")
        state = load_state(resume_from / "state.pt", device)
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        sched.lr_lambdas = [lambda s: lr_factor(s, cfg.warmup_steps, cfg.steps)]
        gen.set_state(state["generator"].cpu())
        start = int(state["step"])
    if env.lead:
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / CONFIG_FILE).write_text(json.dumps(info, indent=2))
    if env.world > 1:
        import torch.distributed as dist

        loss_module = torch.nn.parallel.DistributedDataParallel(
            loss_module, device_ids=[device.index] if device.type == "cuda" else None, find_unused_parameters=True)

    rows = read_loss_log(run_dir / "loss.csv", start)
    sampler = StepSampler(len(dataset), cfg.batch_size, cfg.seed, start, stop, env.rank, env.world)
    loader = torch.utils.data.DataLoader(dataset, batch_sampler=sampler, num_workers=cfg.num_workers,
                                         collate_fn=collate, pin_memory=device.type == "cuda")
    bar = None
    if cfg.progress and env.lead:
        tqdm = require("tqdm", "the training progress bar").tqdm
        bar = tqdm(total=stop, initial=start, desc=label, unit="step", dynamic_ncols=True)
    t0, recent = time.perf_counter(), []
    step = start
    model.train()
    for batch in loader:
        loss = loss_module(_to(batch, device), gen, (env.rank, env.world))
        opt.zero_grad(set_to_none=True)
        loss.backward()  # (DDP averages the gradients over the ranks here)
        grad_norm = float(torch.nn.utils.clip_grad_norm_(params, cfg.grad_clip))
        opt.step()
        sched.step()
        ema_update(ema, model, min(cfg.ema_decay, (1 + step) / (10 + step)))
        step += 1
        logged = loss.detach()
        if env.world > 1:
            dist.all_reduce(logged)
            logged = logged / env.world
        recent.append(float(logged))
        rate = (step - start) / max(time.perf_counter() - t0, 1e-9)
        if step % cfg.log_every == 0 or step == stop:
            rows.append({"step": step, "loss": sum(recent) / len(recent), "lr": sched.get_last_lr()[0],
                         "grad_norm": grad_norm, "steps_per_s": rate})
            recent = []
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{float(loss):.4f}", steps_s=f"{rate:.2f}")
        if env.lead and (step % cfg.checkpoint_every == 0 or step == stop):
            _save(run_dir, step, model, ema, opt, sched, gen)
            write_loss_log(run_dir / "loss.csv", rows)
    if bar is not None:
        bar.close()
    plotted = False
    if env.lead:
        if step == start and resume_from is None:
            _save(run_dir, step, model, ema, opt, sched, gen)
        write_loss_log(run_dir / "loss.csv", rows)
        plotted = write_loss_plot(run_dir, rows, loss_label) if rows else False
    if env.world > 1:
        dist.barrier()  # the checkpoint is written before any rank returns
    wall = time.perf_counter() - t0
    rate = (step - start) / wall if wall > 0 and step > start else None
    if env.lead and step > start:
        from tacbench.jobs import machine_info

        session = {"start_step": start, "step": step, "wall_s": wall, "steps_per_s": rate, "torch_threads": threads,
                   "thread_env": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")},
                   "device": str(device), "world_size": env.world, "torch": torch.__version__,
                   "machine": machine_info()}
        with (run_dir / SESSIONS_FILE).open("a") as f:
            f.write(json.dumps(session) + "\n")
    return {"run": str(run_dir), "start_step": start, "step": step,
            "loss_first": rows[0]["loss"] if rows else None, "loss_last": rows[-1]["loss"] if rows else None,
            "steps_per_s": rate, "wall_s": wall, "torch_threads": threads,
            "device": str(device), "plot": plotted, "world_size": env.world, "rank": env.rank,
            "parameters": sum(p.numel() for p in model.parameters())}

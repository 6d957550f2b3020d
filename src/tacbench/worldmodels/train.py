"""Training world models and the inverse-dynamics model: ``run(WMTrainConfig)`` / ``tacbench wm train``.

A sample is a window of H+1 observation frames t..t+H and the H actions between them
(windows that would need edge padding are skipped). A seeded ``val_fraction`` of the
episodes is held out (the FVD reference set); the split is saved in the run. AdamW, linear
warm-up and cosine decay, gradient clipping, checkpoints (safetensors + ``state.pt``) that
resume exactly (the batch order is a function of (seed, step)), ``loss.csv`` and
``loss.png``. No EMA (the models are deterministic regressors).

Run directory::

    RUN/config.json        model name and config, train config, feature spec, normaliser, split
    RUN/loss.csv           step, loss, lr, grad_norm, steps_per_s
    RUN/checkpoints/step_XXXXXXX/{model.safetensors, state.pt}, RUN/checkpoints/latest
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tacbench._deps import require
from tacbench.data.features import FeatureSpec
from tacbench.data.stats import Normalizer
from tacbench.policies.checkpoint import (
    CheckpointError,
    load_state,
    load_weights,
    read_json,
    save_checkpoint,
    save_weights,
)
from tacbench.policies.checkpoint import latest_checkpoint as _latest_checkpoint
from tacbench.policies.train import (
    _device,
    _read_csv,
    _write_csv,
    _write_plot,
    batch_indices,
    lr_factor,
)
from tacbench.worldmodels.models import (
    MODELS,
    IDMConfig,
    WorldModelConfig,
    build,
    model_config,
    n_parameters,
)

torch = require("torch", "world-model training")
CONFIG_FILE = "config.json"
_RESUMABLE = {"steps", "stop_at", "progress", "device", "checkpoint_every", "log_every", "out"}


@dataclass(frozen=True)
class WMTrainConfig:
    """Attributes:
        model: ``visual_only``, ``vt_concat``, ``vt_crossattn`` or ``idm``.
        model_cfg: the model's config (default: the preset's).
        data, out: episode store and run directory.
        preset: ``smoke`` | ``paper`` | ``custom`` (informational once resolved).
        steps, batch_size, lr, weight_decay, warmup_steps, grad_clip, seed: the optimisation
            (the cosine schedule spans ``steps``).
        stop_at: stop after this step without changing the schedule (resume later).
        camera_size, tactile_size: training resolution of the camera and optical tactile
            images (16x16 pressure maps are kept).
        val_fraction: episodes held out (seeded by ``seed``).
        checkpoint_every, log_every, device, progress: bookkeeping.
    """

    model: str = "vt_crossattn"
    model_cfg: WorldModelConfig | IDMConfig | None = None
    data: str = ""
    out: str = ""
    preset: str = "custom"
    steps: int = 1500
    stop_at: int | None = None
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-6
    warmup_steps: int = 50
    grad_clip: float = 1.0
    seed: int = 0
    camera_size: tuple[int, int] | None = (32, 32)
    tactile_size: tuple[int, int] | None = (24, 32)
    val_fraction: float = 0.1
    checkpoint_every: int = 500
    log_every: int = 10
    device: str = "auto"
    progress: bool = True

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"unknown model {self.model!r}; choose from {', '.join(MODELS)}")
        if self.steps < 1 or self.batch_size < 1:
            raise ValueError(f"steps and batch_size must be >= 1, got {self.steps}, {self.batch_size}")


def smoke(model: str = "vt_crossattn", data: str = "", out: str = "", **overrides) -> WMTrainConfig:
    """CPU in minutes: 32x32 camera, 24x32 optical tactile, d=64, 2 layers, horizon 8, 800 steps of
    batch 16."""
    mc = model_config(model) if model == "idm" else model_config(model, d=64, n_layers=2, horizon=8)
    cfg = WMTrainConfig(model=model, model_cfg=mc, data=data, out=out, preset="smoke", steps=800, batch_size=16,
                        lr=1e-3, camera_size=(32, 32), tactile_size=(24, 32))
    return dataclasses.replace(cfg, **overrides)


def paper(model: str = "vt_crossattn", data: str = "", out: str = "", **overrides) -> WMTrainConfig:
    """A GPU job: 128x128 camera, 120x160 tactile, d=256, 6 layers, horizon 16, 50k steps."""
    mc = (model_config(model, base_channels=64, d=512, hidden=1024, k=16) if model == "idm"
          else model_config(model, base_channels=64, latent_channels=16, d=256, n_layers=6, n_heads=8, horizon=16))
    cfg = WMTrainConfig(model=model, model_cfg=mc, data=data, out=out, preset="paper", steps=50_000, batch_size=64,
                        lr=3e-4, warmup_steps=1000, camera_size=(128, 128), tactile_size=(120, 160),
                        checkpoint_every=5000, log_every=50)
    return dataclasses.replace(cfg, **overrides)


PRESETS = {"smoke": smoke, "paper": paper}


def horizon_of(cfg: WMTrainConfig) -> int:
    mc = cfg.model_cfg or model_config(cfg.model)
    return mc.k if isinstance(mc, IDMConfig) else mc.horizon


def config_to_dict(cfg: WMTrainConfig) -> dict[str, Any]:
    d = dataclasses.asdict(cfg)
    d["model_cfg"] = dataclasses.asdict(cfg.model_cfg) if cfg.model_cfg is not None else None
    return d


def config_from_dict(d: dict[str, Any]) -> WMTrainConfig:
    d = dict(d)
    mc = d.pop("model_cfg", None)
    for k in ("camera_size", "tactile_size"):
        if d.get(k) is not None:
            d[k] = tuple(d[k])
    if mc is not None:
        mc = IDMConfig(**mc) if d["model"] == "idm" else WorldModelConfig(**mc)
    return WMTrainConfig(model_cfg=mc, **d)


def dataset(cfg: WMTrainConfig, episodes: tuple[int, ...] | None, horizon: int | None = None):
    """Windows of ``horizon`` + 1 frames (default: the model's horizon) at the training
    resolution, from the episode positions ``episodes`` of the run's store."""
    from tacbench.data.dataset import DatasetConfig, WindowDataset
    from tacbench.data.features import kind_of, modality_of
    from tacbench.data.store import EpisodeStore

    store = EpisodeStore.open(cfg.data)
    resize = {}
    for key in store.observation_keys:
        f = store.features[key]
        kind = kind_of(f["shape"], f["dtype"])
        if kind == "image":
            size = cfg.tactile_size if modality_of(key, f["source"], kind) == "tactile" else cfg.camera_size
            if size is not None:
                resize[key] = tuple(size)
    h = horizon or horizon_of(cfg)
    return WindowDataset(DatasetConfig(path=cfg.data, obs_horizon=h + 1, action_horizon=h, action_offset=-h,
                                       resize=resize, episodes=episodes, normalize=True))


def valid_indices(ds) -> list[int]:
    """Samples whose window lies inside its episode (no edge padding)."""
    return [i for i in range(len(ds)) if not ds.window(i)[3].any()]






WM_CHECKPOINT_FILES = ("model.safetensors", "state.pt")


def latest_checkpoint(run: str | Path) -> Path | None:
    """The world-model checkpoint ``RUN/checkpoints/latest`` names (same rules as the policy
    trainer's: a pointer that names no complete checkpoint of the run is an error)."""
    return _latest_checkpoint(run, WM_CHECKPOINT_FILES)


def _save(run: Path, step: int, model, opt, sched) -> None:
    def write(d: Path) -> None:
        save_weights(model, d / "model.safetensors")
        torch.save({"step": step, "optimizer": opt.state_dict(), "scheduler": sched.state_dict()}, d / "state.pt")

    save_checkpoint(run, step, write)




def load_model(run: str | Path, device: str = "cpu"):
    """(model in eval mode, info {"name", "cfg", "train_cfg", "spec", "normalizer", "step", "split"})."""
    run = Path(run)
    if not (run / CONFIG_FILE).is_file():
        raise ValueError(f"{run} is not a world-model run (no {CONFIG_FILE})")
    info = read_json(run / CONFIG_FILE, "the world-model run's configuration")
    if info.get("kind") != "worldmodel":
        raise ValueError(f"{run} is not a world-model run (it is a {info.get('kind', 'policy')} run)")
    cfg = config_from_dict(info["train"])
    spec = FeatureSpec.from_dict(info["feature_spec"])
    path = latest_checkpoint(run)
    if path is None:
        raise CheckpointError(f"{run} has no checkpoint yet")
    model = build(cfg.model, cfg.model_cfg, spec)
    load_weights(model, path / "model.safetensors")
    return model.to(_device(device)).eval(), {
        "name": cfg.model, "cfg": cfg.model_cfg, "train_cfg": cfg, "spec": spec,
        "normalizer": Normalizer.from_dict(info["normalizer"]), "step": int(path.name.split("_")[-1]),
        "split": info["split"]}


def _to(batch, device):
    return {"obs": {k: v.to(device) for k, v in batch["obs"].items()}, "action": batch["action"].to(device)}


def run(cfg: WMTrainConfig) -> dict[str, Any]:
    """Train (or resume) one world model or IDM; returns a summary."""
    if not cfg.data or not cfg.out:
        raise ValueError("WMTrainConfig needs data (an episode store) and out (a run directory)")
    if cfg.model_cfg is None:
        cfg = dataclasses.replace(cfg, model_cfg=model_config(cfg.model))
    from tacbench.data.dataset import episode_split
    from tacbench.data.store import EpisodeStore

    n_eps = len(EpisodeStore.open(cfg.data).episodes(success_only=True))
    train_eps, val_eps = episode_split(n_eps, cfg.val_fraction, cfg.seed)
    ds = dataset(cfg, train_eps)
    index = valid_indices(ds)
    if not index:
        raise ValueError(f"no training window of {horizon_of(cfg)} steps fits in the episodes of {cfg.data}")
    device = _device(cfg.device)
    torch.manual_seed(cfg.seed)
    model = build(cfg.model, cfg.model_cfg, ds.feature_spec).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: lr_factor(s, cfg.warmup_steps, cfg.steps))
    run_dir = Path(cfg.out)
    start = 0
    resume = latest_checkpoint(run_dir) if (run_dir / CONFIG_FILE).exists() else None
    if resume is not None:
        old = read_json(run_dir / CONFIG_FILE, "the world-model run's configuration").get("train")
        if not isinstance(old, dict):
            raise CheckpointError(f"{run_dir / CONFIG_FILE}: has no 'train' configuration")
        new = json.loads(json.dumps(config_to_dict(cfg)))
        diff = sorted(k for k in set(old) | set(new) if k not in _RESUMABLE and old.get(k) != new.get(k))
        if diff:
            raise ValueError(f"{run_dir} holds a run with a different configuration ({', '.join(diff)})")
        load_weights(model, resume / "model.safetensors")
        state = load_state(resume / "state.pt", device)
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        sched.lr_lambdas = [lambda s: lr_factor(s, cfg.warmup_steps, cfg.steps)]
        start = int(state["step"])
    run_dir.mkdir(parents=True, exist_ok=True)
    info = {"kind": "worldmodel", "model": cfg.model, "train": config_to_dict(cfg),
            "feature_spec": ds.feature_spec.to_dict(), "normalizer": ds.normalizer.to_dict(),
            "split": {"train": list(train_eps), "val": list(val_eps)}, "samples": len(index)}
    (run_dir / CONFIG_FILE).write_text(json.dumps(info, indent=2))

    from tacbench.data.dataset import default_collate

    rows = _read_csv(run_dir / "loss.csv", start)
    bar = None
    if cfg.progress:
        tqdm = require("tqdm", "the training progress bar").tqdm
        bar = tqdm(total=cfg.stop_at or cfg.steps, initial=start, desc=f"wm train {cfg.model}", unit="step", dynamic_ncols=True)
    t0, recent, step = time.perf_counter(), [], start
    model.train()
    stop = cfg.steps if cfg.stop_at is None else min(cfg.stop_at, cfg.steps)
    for step in range(start, stop):
        idx = [index[i] for i in batch_indices(len(index), cfg.batch_size, cfg.seed, step)]
        batch = _to(default_collate([ds[i] for i in idx]), device)
        loss, _parts = model.loss(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip))
        opt.step()
        sched.step()
        recent.append(float(loss.detach()))
        done = step + 1
        rate = (done - start) / max(time.perf_counter() - t0, 1e-9)
        if done % cfg.log_every == 0 or done == stop:
            rows.append({"step": done, "loss": sum(recent) / len(recent), "lr": sched.get_last_lr()[0],
                         "grad_norm": grad_norm, "steps_per_s": rate})
            recent = []
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{float(loss):.4f}", steps_s=f"{rate:.1f}", refresh=False)
        if done % cfg.checkpoint_every == 0 or done == stop:
            _save(run_dir, done, model, opt, sched)
            _write_csv(run_dir / "loss.csv", rows)
        step = done
    if bar is not None:
        bar.close()
    _write_csv(run_dir / "loss.csv", rows)
    plotted = _write_plot(run_dir, rows) if rows else False
    wall = time.perf_counter() - t0
    return {"run": str(run_dir), "model": cfg.model, "preset": cfg.preset, "start_step": start, "step": step,
            "loss_first": rows[0]["loss"] if rows else None, "loss_last": rows[-1]["loss"] if rows else None,
            "steps_per_s": (step - start) / wall if step > start else None, "wall_s": wall,
            "parameters": n_parameters(model), "samples": len(index), "plot": plotted}

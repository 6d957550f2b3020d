"""Training world models and the inverse-dynamics model: ``run(WMTrainConfig)`` / ``tacbench wm train``.

A sample is a window of H+1 observation frames t..t+H and the H actions between them
(windows that would need edge padding are skipped). A seeded ``val_fraction`` of the
episodes is held out (the FVD reference set); the split is saved in the run. The loop is the
policies' (:func:`tacbench.training.loop.fit`): AdamW, linear warm-up and cosine decay,
gradient clipping, EMA weights (what :func:`load_model` loads by default), exact resume, DDP
under torchrun, ``loss.csv`` and ``loss.png``. The loss is the model's own (deterministic: the
generator ``fit`` passes is unused).

Run directory::

    RUN/config.json        model name and config, train config, feature spec, normaliser, split
    RUN/loss.csv           step, loss, lr, grad_norm, steps_per_s
    RUN/checkpoints/step_XXXXXXX/{model,ema}.safetensors, state.pt; RUN/checkpoints/latest
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tacbench._deps import require
from tacbench.data.features import FeatureSpec
from tacbench.data.stats import Normalizer
from tacbench.training.checkpoint import CheckpointError, latest_checkpoint, load_weights, read_json
from tacbench.training.loop import CONFIG_FILE, fit, resolve_device, setup
from tacbench.worldmodels.models import (
    MODELS,
    IDMConfig,
    WorldModelConfig,
    build,
    model_config,
    n_parameters,
)

torch = require("torch", "world-model training")
_RESUMABLE = {"steps", "stop_at", "progress", "num_workers", "device", "checkpoint_every", "log_every", "out",
              "threads"}


@dataclass(frozen=True)
class WMTrainConfig:
    """Attributes:
        model: ``visual_only``, ``vt_concat``, ``vt_crossattn`` or ``idm``.
        model_cfg: the model's config (default: the preset's).
        data, out: episode store and run directory.
        preset: ``smoke`` | ``cpu`` | ``paper`` | ``custom`` (informational once resolved).
        steps, batch_size, lr, weight_decay, warmup_steps, grad_clip, seed: the optimisation
            (the cosine schedule spans ``steps``).
        ema_decay: EMA decay of the weights (ramped up as (1 + k) / (10 + k) early on).
        stop_at: stop after this step without changing the schedule (resume later).
        camera_size, tactile_size: training resolution of the camera and optical tactile
            images (16x16 pressure maps are kept).
        val_fraction: episodes held out (seeded by ``seed``).
        checkpoint_every, log_every, num_workers, device, progress: bookkeeping.
        threads: torch intra-op threads (default 1, as ``TrainConfig.threads``; None: torch's
            default of one per core).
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
    ema_decay: float = 0.995
    seed: int = 0
    camera_size: tuple[int, int] | None = (32, 32)
    tactile_size: tuple[int, int] | None = (24, 32)
    val_fraction: float = 0.1
    checkpoint_every: int = 500
    log_every: int = 10
    num_workers: int = 0
    device: str = "auto"
    threads: int | None = 1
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


def cpu(model: str = "vt_crossattn", data: str = "", out: str = "", **overrides) -> WMTrainConfig:
    """The CPU tables (benchmarks/tables345_cpu.sh; one torch thread, under 30 minutes a run on a
    2-core machine, benchmarks/RESULTS.md): 64x64 camera (at 32x32 the IDM cannot resolve the
    hand, about 3 cm a pixel), 24x32 optical tactile, 16x16 pressure maps kept.

    World models: d=96, 2 layers, horizon 8, 2000 steps of batch 16 (0.8 steps/s at batch 32 with
    the machine's two cores shared by three jobs). IDM: k = 8, the camera frames only, 2000 steps
    of batch 32. Without the proprioception: an IDM that reads it partly acts as a policy of the
    current state and opens doors with random goals (tests/worldmodels/test_oracles.py). Without
    touch: on sliding_door_open with FlexiTac (100 demonstrations) the IDM that also read the
    tactile maps reached the lower training loss (0.0035 against 0.0046) but opened the door with
    the true goals in 5 of 30 episodes, the camera-only one in 29 of 30 (benchmarks/RESULTS.md).
    The world models' touch is then judged by the tactile FD and the phantom-contact metric, not
    by CLRS."""
    if model == "idm":
        mc, steps, batch = model_config("idm", k=8, use_proprio=False, use_touch=False), 2000, 32
    else:
        mc, steps, batch = model_config(model, d=96, n_layers=2, horizon=8), 2000, 16
    cfg = WMTrainConfig(model=model, model_cfg=mc, data=data, out=out, preset="cpu", steps=steps, batch_size=batch,
                        lr=1e-3, warmup_steps=50, camera_size=(64, 64), tactile_size=(24, 32), checkpoint_every=500)
    return dataclasses.replace(cfg, **overrides)


PRESETS = {"smoke": smoke, "cpu": cpu, "paper": paper}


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
    from tacbench.data.dataset import DatasetConfig, WindowDataset, training_resize
    from tacbench.data.store import EpisodeStore

    resize = training_resize(EpisodeStore.open(cfg.data), cfg.camera_size, cfg.tactile_size)
    h = horizon or horizon_of(cfg)
    return WindowDataset(DatasetConfig(path=cfg.data, obs_horizon=h + 1, action_horizon=h, action_offset=-h,
                                       resize=resize, episodes=episodes, normalize=True))


def valid_indices(ds) -> list[int]:
    """Samples whose window lies inside its episode (no edge padding)."""
    return [i for i in range(len(ds)) if not ds.window(i)[3].any()]


class _Loss(torch.nn.Module):
    """The model's loss as ``forward(batch, generator, shard)``, what :func:`fit` calls."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.model = model

    def forward(self, batch, generator, shard):
        return self.model.loss(batch)[0]


def load_model(run: str | Path, device: str = "cpu", ema: bool = True):
    """(model in eval mode, info {"name", "cfg", "train_cfg", "spec", "normalizer", "step",
    "split"}) from the latest checkpoint; EMA weights unless ``ema=False``."""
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
    load_weights(model, path / ("ema.safetensors" if ema else "model.safetensors"))
    return model.to(resolve_device(device)).eval(), {
        "name": cfg.model, "cfg": cfg.model_cfg, "train_cfg": cfg, "spec": spec,
        "normalizer": Normalizer.from_dict(info["normalizer"]), "step": int(path.name.split("_")[-1]),
        "split": info["split"]}


def run(cfg: WMTrainConfig) -> dict[str, Any]:
    """Train (or resume) one world model or IDM; returns a summary."""
    if not cfg.data or not cfg.out:
        raise ValueError("WMTrainConfig needs data (an episode store) and out (a run directory)")
    if cfg.model_cfg is None:
        cfg = dataclasses.replace(cfg, model_cfg=model_config(cfg.model))
    from tacbench.data.dataset import default_collate, episode_split
    from tacbench.data.store import EpisodeStore
    from tacbench.tasks import require_platform

    store = EpisodeStore.open(cfg.data)
    require_platform(store.task, "panda", "world-model training", registered_only=True)  # two pads (TACTILE_KEYS)
    n_eps = len(store.episodes(success_only=True))
    train_eps, val_eps = episode_split(n_eps, cfg.val_fraction, cfg.seed)
    ds = dataset(cfg, train_eps)
    index = valid_indices(ds)
    if not index:
        raise ValueError(f"no training window of {horizon_of(cfg)} steps fits in the episodes of {cfg.data}")
    env = setup(cfg.device, cfg.batch_size)
    torch.manual_seed(cfg.seed)
    model = build(cfg.model, cfg.model_cfg, ds.feature_spec).to(env.device)
    info = {"kind": "worldmodel", "model": cfg.model, "train": config_to_dict(cfg),
            "feature_spec": ds.feature_spec.to_dict(), "normalizer": ds.normalizer.to_dict(),
            "split": {"train": list(train_eps), "val": list(val_eps)}, "samples": len(index)}
    summary = fit(cfg, env, model, _Loss(model), torch.utils.data.Subset(ds, index), default_collate, info,
                  _RESUMABLE, f"wm train {cfg.model}", "training loss")
    return {**summary, "model": cfg.model, "preset": cfg.preset, "parameters": n_parameters(model),
            "samples": len(index)}

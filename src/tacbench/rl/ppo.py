"""PPO baseline: ``train(RLConfig)`` / ``tacbench rl train``, evaluated by ``tacbench rl eval``.

Observation: one float32 vector (:class:`FlatObs`): the env's visible ``state``
(``obs_state=True``) and ``proprio``, and with ``touch`` both pads' ``summary``
(``tactile_mode="summary"``: contact area, centroid, normal force, net shear;
:mod:`tacbench.sensors.outputs`). The sensor is the same with and without touch (the gel pads
are part of the physics), so the two variants differ only in what the policy sees: the RL
touch gap. No camera.

Training: Stable-Baselines3 PPO with a Gaussian MLP policy on ``n_envs`` env processes
(``SubprocVecEnv``; ``"dummy"`` runs them in this process), observations and rewards
normalised by running statistics (``VecNormalize``), episodes logged by ``VecMonitor``.
Finished episodes (env steps so far, return, length, success) go to ``RUN/curve.csv``.

Files, no pickle: ``RUN/config.json``; ``RUN/checkpoints/step_NNNNNNN/model.safetensors``
(the policy's weights) and ``state.pt`` (optimiser, normaliser statistics, step count; read
with ``torch.load(weights_only=True)``). Loading rebuilds the policy from ``config.json`` and
loads the weights; SB3's own ``.zip`` format, whose metadata is cloudpickled, is not used.
Resuming continues from the latest checkpoint (weights, optimiser, normaliser, step count,
curve); it is not bit-exact (the envs' and the sampler's random streams restart from a seed
derived from the step count).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from tacbench._deps import require
from tacbench._io import atomic_write_text

OBS_PARTS = ("state", "touch")
RL_FILES = ("model.safetensors", "state.pt")
CURVE_FIELDS = ("env_steps", "return", "length", "success")


@dataclass(frozen=True)
class RLConfig:
    """Attributes:
        task: task name; sensor: tactile sensor (the same for both observation variants).
        obs: observation parts, ``("state",)`` or ``("state", "touch")``.
        timesteps: total env steps to train for (all envs together).
        out: run directory (resumed if it holds a checkpoint).
        n_envs: parallel envs; vectorization: ``"subproc"`` (processes) or ``"dummy"``.
        seed: seed of the envs and the policy.
        n_steps, batch_size, n_epochs, learning_rate, gamma, gae_lambda, clip_range,
            ent_coef, vf_coef, max_grad_norm: PPO's (``n_steps`` per env per update).
        net_arch: hidden layer sizes of the policy and value MLPs.
        log_std_init: initial log standard deviation of the Gaussian policy.
        checkpoint_every: env steps between checkpoints.
        max_episode_steps: training episode length (default: the task's; evaluation always
            uses the task's).
        progress: print a line per checkpoint.
    """

    task: str = ""
    sensor: str = "flexitac"
    obs: tuple[str, ...] = ("state",)
    timesteps: int = 200_000
    out: str = ""
    n_envs: int = 2
    vectorization: str = "subproc"
    seed: int = 0
    n_steps: int = 512
    batch_size: int = 256
    n_epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    net_arch: tuple[int, ...] = (256, 256)
    log_std_init: float = -0.5
    checkpoint_every: int = 20_000
    max_episode_steps: int | None = None
    progress: bool = True

    def __post_init__(self) -> None:
        if not self.task or not self.out:
            raise ValueError("RLConfig.task and RLConfig.out must be given")
        if "state" not in self.obs or any(p not in OBS_PARTS for p in self.obs) or len(set(self.obs)) != len(self.obs):
            raise ValueError(f"RLConfig.obs must be 'state' or 'state,touch', got {','.join(self.obs)!r}")
        if self.vectorization not in ("subproc", "dummy"):
            raise ValueError(f"RLConfig.vectorization must be 'subproc' or 'dummy', got {self.vectorization!r}")
        for name in ("timesteps", "n_envs", "n_steps", "batch_size", "n_epochs", "checkpoint_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"RLConfig.{name} must be at least 1, got {getattr(self, name)}")
        if (self.n_steps * self.n_envs) % self.batch_size:
            raise ValueError(f"n_steps * n_envs ({self.n_steps * self.n_envs}) must be a multiple of batch_size "
                             f"({self.batch_size})")

    @property
    def label(self) -> str:
        return "ppo (" + "+".join(self.obs) + ")"


def env_options(sensor: str) -> dict[str, Any]:
    """``tacbench.make`` options of both variants (the touch summary is computed either way,
    where the sensor has touch)."""
    from tacbench.sensors import get_sensor

    opts: dict[str, Any] = {"obs_state": True, "observe_rgb": False}
    if get_sensor(sensor).has_touch:
        opts["tactile_mode"] = "summary"
    return opts


def obs_keys(obs: tuple[str, ...], sensor: str) -> tuple[str, ...]:
    """The env keys :class:`FlatObs` concatenates, in order."""
    from tacbench.sensors import get_sensor

    keys = ("state", "proprio")
    if "touch" in obs:
        if not get_sensor(sensor).has_touch:
            raise ValueError(f"obs 'touch' needs a sensor with touch, not {sensor!r}")
        keys += ("tactile_left", "tactile_right")
    return keys


class FlatObs(gym.ObservationWrapper):
    """The dict observation as one float32 vector: ``keys`` concatenated in order."""

    def __init__(self, env, keys: tuple[str, ...]):
        super().__init__(env)
        missing = [k for k in keys if k not in env.observation_space.spaces]
        if missing:
            raise ValueError(f"the env does not observe {missing}")
        self.keys = keys
        dim = sum(int(np.prod(env.observation_space[k].shape)) for k in keys)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)

    def observation(self, obs):
        return flatten(obs, self.keys)


def flatten(obs: dict[str, np.ndarray], keys: tuple[str, ...]) -> np.ndarray:
    return np.concatenate([np.asarray(obs[k], np.float32).reshape(-1) for k in keys])


def make_flat_env(task: str, sensor: str, obs: tuple[str, ...], max_episode_steps: int | None = None):
    """One env as PPO sees it (:class:`FlatObs` over ``tacbench.make``)."""
    from tacbench.envs import make

    opts = env_options(sensor)
    if max_episode_steps is not None:
        opts["max_episode_steps"] = max_episode_steps
    env = make(task, sensor=sensor, render_mode=None, **opts)
    return FlatObs(env, obs_keys(obs, sensor))


def _env_fn(cfg: RLConfig):
    task, sensor, obs, steps = cfg.task, cfg.sensor, cfg.obs, cfg.max_episode_steps

    def build():
        import os

        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        return make_flat_env(task, sensor, obs, steps)

    return build


def _policy_kwargs(cfg: RLConfig) -> dict[str, Any]:
    import torch

    arch = list(cfg.net_arch)
    return {"net_arch": {"pi": arch, "vf": arch}, "activation_fn": torch.nn.Tanh, "log_std_init": cfg.log_std_init}


def _save(run: Path, model, venv, steps: int) -> None:
    import torch

    from tacbench.training.checkpoint import save_checkpoint, save_weights

    rms = venv.obs_rms
    state = {"step": steps, "optimizer": model.policy.optimizer.state_dict(),
             "obs_mean": torch.as_tensor(rms.mean), "obs_var": torch.as_tensor(rms.var), "obs_count": float(rms.count),
             "ret_mean": torch.as_tensor(venv.ret_rms.mean), "ret_var": torch.as_tensor(venv.ret_rms.var),
             "ret_count": float(venv.ret_rms.count)}

    def write(tmp: Path) -> None:
        save_weights(model.policy, tmp / "model.safetensors")
        torch.save(state, tmp / "state.pt")

    save_checkpoint(run, steps, write)


def _write_curve(run: Path, rows: list[dict[str, Any]]) -> None:
    import io

    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=CURVE_FIELDS)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(run / "curve.csv", buf.getvalue())


def read_curve(run: str | Path) -> list[dict[str, float]]:
    """``RUN/curve.csv`` rows (finished training episodes), oldest first; [] if none yet."""
    path = Path(run) / "curve.csv"
    if not path.is_file():
        return []
    with path.open() as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _check_resume(run: Path, cfg: RLConfig) -> None:
    path = run / "config.json"
    if not path.is_file():
        return
    old = json.loads(path.read_text())
    if old.get("kind") != "rl":
        raise ValueError(f"{run} holds a run that is not an RL run; choose another --out")
    mine = _to_json(cfg)
    keep = ("timesteps", "progress", "checkpoint_every", "vectorization")
    diff = sorted(k for k in mine if k not in keep and old["rl"].get(k) != mine[k])
    if diff:
        raise ValueError(f"{run} was trained with other settings ({', '.join(diff)}); resume with the same ones "
                         "or choose another --out")


def _to_json(cfg: RLConfig) -> dict[str, Any]:
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def train(cfg: RLConfig) -> dict[str, Any]:
    """Train (or resume) PPO; returns a summary (steps, wall time, last episodes' success)."""
    sb3 = require("stable_baselines3", "the PPO baseline (pip install 'tacbench[rl]')")
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor, VecNormalize

    from tacbench.tasks import require_platform
    from tacbench.training.checkpoint import latest_checkpoint, load_state, load_weights

    require_platform(cfg.task, "panda", "the PPO baseline")  # a 7-D action and two pads
    obs_keys(cfg.obs, cfg.sensor)
    run = Path(cfg.out)
    _check_resume(run, cfg)
    run.mkdir(parents=True, exist_ok=True)
    last = latest_checkpoint(run, files=RL_FILES)
    state = load_state(last / "state.pt", "cpu") if last else None
    done = int(state["step"]) if state else 0
    rows = [r for r in read_curve(run) if r["env_steps"] <= done]
    if done >= cfg.timesteps:
        return _summary(cfg, done, rows, 0.0)
    atomic_write_text(run / "config.json", json.dumps({"kind": "rl", "rl": _to_json(cfg),
                                                        "env_options": env_options(cfg.sensor),
                                                        "obs_keys": list(obs_keys(cfg.obs, cfg.sensor))}, indent=2))
    torch.set_num_threads(1)
    fns = [_env_fn(cfg) for _ in range(cfg.n_envs)]
    venv = SubprocVecEnv(fns, start_method="spawn") if cfg.vectorization == "subproc" else DummyVecEnv(fns)
    venv = VecNormalize(VecMonitor(venv, info_keywords=("is_success",)), norm_obs=True, norm_reward=True,
                        gamma=cfg.gamma)
    venv.seed(cfg.seed + done)
    model = sb3.PPO("MlpPolicy", venv, n_steps=cfg.n_steps, batch_size=cfg.batch_size, n_epochs=cfg.n_epochs,
                    learning_rate=cfg.learning_rate, gamma=cfg.gamma, gae_lambda=cfg.gae_lambda,
                    clip_range=cfg.clip_range, ent_coef=cfg.ent_coef, vf_coef=cfg.vf_coef,
                    max_grad_norm=cfg.max_grad_norm, policy_kwargs=_policy_kwargs(cfg), seed=cfg.seed + done,
                    device="cpu", verbose=0)
    if state:
        load_weights(model.policy, last / "model.safetensors")
        model.policy.optimizer.load_state_dict(state["optimizer"])
        venv.obs_rms.mean, venv.obs_rms.var = state["obs_mean"].numpy(), state["obs_var"].numpy()
        venv.obs_rms.count = state["obs_count"]
        venv.ret_rms.mean, venv.ret_rms.var = state["ret_mean"].numpy(), state["ret_var"].numpy()
        venv.ret_rms.count = state["ret_count"]
        model.num_timesteps = done

    class Log(BaseCallback):
        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                ep = info.get("episode")
                if ep is not None:
                    rows.append({"env_steps": self.num_timesteps, "return": float(ep["r"]), "length": int(ep["l"]),
                                 "success": float(bool(ep.get("is_success", False)))})
            return True

    t0 = time.perf_counter()
    try:
        while model.num_timesteps < cfg.timesteps:
            chunk = min(cfg.checkpoint_every, cfg.timesteps - model.num_timesteps)
            model.learn(total_timesteps=chunk, callback=Log(), reset_num_timesteps=False, progress_bar=False)
            _save(run, model, venv, model.num_timesteps)
            _write_curve(run, rows)
            if cfg.progress:
                recent = rows[-20:]
                rate = np.mean([r["success"] for r in recent]) if recent else float("nan")
                print(f"ppo {cfg.task} {cfg.label}: {model.num_timesteps} env steps, {len(rows)} episodes, "
                      f"last-20 success {rate:.0%}, {time.perf_counter() - t0:.0f} s", flush=True)
    finally:
        venv.close()
    return _summary(cfg, model.num_timesteps, rows, time.perf_counter() - t0)


def _summary(cfg: RLConfig, steps: int, rows: list[dict[str, Any]], wall: float) -> dict[str, Any]:
    recent = rows[-50:]
    return {"out": cfg.out, "task": cfg.task, "sensor": cfg.sensor, "obs": list(cfg.obs), "env_steps": steps,
            "episodes": len(rows), "recent_success": float(np.mean([r["success"] for r in recent])) if recent else None,
            "wall_s": wall, "env_steps_per_s": steps / wall if wall else None}


# -------------------------------------------------------------------------------------------
# Loading a run for evaluation


def is_rl_run(run: str | Path) -> bool:
    path = Path(run) / "config.json"
    try:
        return json.loads(path.read_text()).get("kind") == "rl"
    except (OSError, ValueError, AttributeError):
        return False


class PPOAgent:
    """A trained PPO policy acting on env observations: ``reset()``, ``act(obs) -> (7,)``
    (the Gaussian's mean: deterministic), with the run's observation normalisation."""

    CLIP_OBS = 10.0  # VecNormalize's default clip

    def __init__(self, run: str | Path, checkpoint: str | None = None):
        require("stable_baselines3", "the PPO baseline (pip install 'tacbench[rl]')")
        import torch
        from gymnasium import spaces
        from stable_baselines3.common.policies import ActorCriticPolicy

        from tacbench.training.checkpoint import (
            CheckpointError,
            checkpoint_dir,
            latest_checkpoint,
            load_state,
            load_weights,
            read_json,
        )

        run = Path(run)
        meta = read_json(run / "config.json", "the RL run's configuration")
        if meta.get("kind") != "rl":
            raise CheckpointError(f"{run} is not an RL run")
        fields = {f.name for f in dataclasses.fields(RLConfig)}
        raw = {k: v for k, v in meta["rl"].items() if k in fields}
        raw["obs"], raw["net_arch"] = tuple(raw["obs"]), tuple(raw["net_arch"])
        self.cfg = RLConfig(**raw)
        self.keys = tuple(meta["obs_keys"])
        path = checkpoint_dir(run, checkpoint, files=RL_FILES) if checkpoint else latest_checkpoint(run, files=RL_FILES)
        if path is None:
            raise CheckpointError(f"{run} has no checkpoint yet")
        state = load_state(path / "state.pt", "cpu")
        self.step = int(state["step"])
        self.mean = state["obs_mean"].numpy().astype(np.float32)
        self.std = np.sqrt(state["obs_var"].numpy() + 1e-8).astype(np.float32)
        box = spaces.Box(-np.inf, np.inf, self.mean.shape, np.float32)
        act = spaces.Box(-1.0, 1.0, (7,), np.float32)
        self.policy = ActorCriticPolicy(box, act, lambda _: 0.0, **_policy_kwargs(self.cfg))
        load_weights(self.policy, path / "model.safetensors")
        self.policy.eval()
        torch.set_num_threads(1)

    def reset(self) -> None:
        pass

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        import torch

        x = np.clip((flatten(obs, self.keys) - self.mean) / self.std, -self.CLIP_OBS, self.CLIP_OBS)
        with torch.no_grad():
            a = self.policy._predict(torch.as_tensor(x[None]), deterministic=True)
        return np.clip(a.numpy()[0], -1.0, 1.0).astype(np.float32)

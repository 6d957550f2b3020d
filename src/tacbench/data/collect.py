"""Parallel expert demonstration collection into an episode store.

Attempt ``j`` of a collection runs the task's privileged expert for one episode seeded with
``derive_seed(base_seed, j)``. Attempts run in ``workers`` processes (or Ray tasks); the
dataset is the first ``episodes`` successful attempts in attempt order (plus, with
``keep_failures``, the failed attempts before the last of them), so it does not depend on the
number of workers, on timing, or on whether the collection was interrupted and resumed.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import socket
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tacbench._deps import require
from tacbench._protocol import COLLECT_SEED_RULE, derive_seed
from tacbench.data.store import (
    EpisodeStore,
    StoreError,
    commit_episode,
    damage_report,
    features_from_space,
)
from tacbench.jobs import BACKENDS, open_pool

DEFAULT_EPISODE_FN = "tacbench.data.collect:run_expert_episode"


@dataclass(frozen=True)
class CollectConfig:
    """Attributes:
        task: registry name of the task (``tacbench.list_tasks()``).
        sensor: tactile sensor on both pads (``tacbench.list_sensors()``).
        episodes: number of successful demonstrations wanted.
        out: the store directory (created, or resumed if it holds the same collection).
        workers: parallel worker processes (or concurrent Ray tasks).
        base_seed: attempt j is seeded with ``derive_seed(base_seed, j)``.
        keep_failures: also store the frames of failed attempts (flagged ``success=False``).
        max_attempts: stop after this many attempts even if fewer episodes succeeded
            (default: ``2 * episodes + 10``).
        stop_on_success: end an episode at the first step where success has held.
        episode_timeout_s: a worker running one episode longer than this is killed and the
            attempt retried.
        retries: how many times a crashed or timed-out attempt is retried (same seed).
        backend: ``"process"`` (local worker processes) or ``"ray"`` (Ray tasks).
        ray_address: Ray cluster to connect to (``"auto"``: the running cluster; ``"local"``:
            start a private one bound to 127.0.0.1). Ignored if Ray is already initialised.
        env_options: extra ``tacbench.make`` keyword arguments as (name, value) pairs,
            e.g. ``(("camera_size", (128, 128)),)``.
        episode_fn: ``"module:function"`` that runs one episode, ``fn(env, seed,
            stop_on_success) -> (arrays, summary)`` (default: the task's expert); with
            ``action_noise`` > 0 it is also passed ``action_noise=``.
        action_noise: DART-style noise injection (Laskey et al. 2017): the env executes the
            expert's action plus zero-mean Gaussian noise of this standard deviation on the six
            arm dimensions (normalised action units, clipped to [-1, 1]; the binary gripper is
            not perturbed), while the store records the expert's clean action as the label, so a
            policy sees states off the expert's path together with the expert's correction. The
            noise comes from the episode seed; a non-zero setting is part of the store's
            identity (``meta["action_noise"]``).
        progress: show a progress bar (episodes, success rate, episodes/min).
    """

    task: str = "stack_cube"
    sensor: str = "none"
    episodes: int = 200
    out: str = "data/stack_cube_none"
    workers: int = 1
    base_seed: int = 0
    keep_failures: bool = False
    max_attempts: int | None = None
    stop_on_success: bool = True
    episode_timeout_s: float = 300.0
    retries: int = 2
    backend: str = "process"
    ray_address: str = "auto"
    env_options: tuple[tuple[str, Any], ...] = ()
    episode_fn: str = DEFAULT_EPISODE_FN
    progress: bool = True
    action_noise: float = 0.0


# -------------------------------------------------------------------------------------------
# One episode


NOISE_STREAM = 0x4E4F495345  # mixes the episode seed into the noise generator's seed ("NOISE")


def arm_dims(env) -> list[int]:
    """The action dimensions noise injection perturbs: all but the gripper commands (the first
    six on the Panda; both arms' joint deltas on ALOHA)."""
    grips = set(env.unwrapped.world.gripper_dims)
    return [i for i in range(env.action_space.shape[0]) if i not in grips]


def run_expert_episode(env, seed: int, stop_on_success: bool = True,
                       action_noise: float = 0.0) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Roll out the privileged expert from ``env.reset(seed=seed)``; with ``action_noise`` > 0
    the env executes the expert's action plus Gaussian noise on the arm dimensions (see
    :class:`CollectConfig`) and ``action`` still holds the expert's clean action.

    Frame t holds the observation before action t, the action, the reward after it and the
    held-success flag after it. Returns ``(arrays, summary)``: arrays {obs key: (T, ...),
    "action": (T, A) float32, "reward": (T,) float32, "success": (T,) bool}; summary with
    ``success`` (held success at the end, false if the simulation became unstable),
    ``success_ever``, ``sim_unstable``, ``return``, ``steps``.
    """
    u = env.unwrapped
    obs, info = env.reset(seed=seed)
    horizon = int(u.max_episode_steps)
    buf = {k: np.empty((horizon, *s.shape), s.dtype) for k, s in env.observation_space.spaces.items()}
    actions = np.empty((horizon, *env.action_space.shape), np.float32)
    rewards = np.empty(horizon, np.float32)
    success = np.empty(horizon, bool)
    total, t, unstable = 0.0, 0, False
    noise_rng = np.random.default_rng([NOISE_STREAM, int(seed)]) if action_noise > 0 else None
    dims = arm_dims(env)
    while t < horizon:
        action = u.expert_action()
        for key, b in buf.items():
            b[t] = obs[key]
        actions[t] = action
        if noise_rng is not None:
            executed = action.copy()
            executed[dims] = np.clip(executed[dims] + noise_rng.normal(0.0, action_noise, len(dims)), -1, 1)
            action = executed.astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        rewards[t], success[t] = reward, info["success"]
        total += float(reward)
        t += 1
        unstable = bool(info["sim_unstable"])
        if unstable or terminated or truncated or (stop_on_success and info["success"]):
            break
    arrays = {**{k: b[:t] for k, b in buf.items()}, "action": actions[:t], "reward": rewards[:t],
              "success": success[:t]}
    summary = {"success": bool(info["success"]) and not unstable, "success_ever": bool(info["success_ever"]),
               "sim_unstable": unstable, "return": total, "steps": t}
    return arrays, summary


# -------------------------------------------------------------------------------------------
# Worker side (runs in worker processes and Ray workers)

class _Worker:
    """A collection worker's context: one env, reused across its attempts."""

    def __init__(self, spec: Mapping[str, Any]):
        from tacbench.envs import make

        self.spec = spec
        self.env = make(spec["task"], sensor=spec["sensor"], **dict(spec["env_options"]))

    def close(self) -> None:
        self.env.close()


def _load_fn(path: str) -> Callable:
    module, _, name = path.partition(":")
    if not module or not name:
        raise ValueError(f"episode_fn must be 'module:function', got {path!r}")
    return getattr(importlib.import_module(module), name)


def _attempt(worker: _Worker, job: tuple[int, int, str | None]):
    """Run one attempt ``(attempt, seed, root)``. With ``root`` the worker commits the episode to
    the store itself and returns the summary; without (Ray), it returns ``(summary, arrays or
    None)`` for the driver to commit."""
    attempt, seed, root = job
    spec, start = worker.spec, time.perf_counter()
    noise = {"action_noise": spec["action_noise"]} if spec.get("action_noise", 0.0) > 0 else {}
    arrays, summary = _load_fn(spec["episode_fn"])(worker.env, seed, spec["stop_on_success"], **noise)
    keep = summary["success"] or spec["keep_failures"]
    attrs = {"attempt": attempt, "seed": seed, **summary, "wall_s": time.perf_counter() - start,
             "worker": f"{socket.gethostname()}:{os.getpid()}"}
    if root is None:
        return attrs, (arrays if keep else None)
    commit_episode(Path(root), attempt, arrays if keep else None, attrs, spec["features"])
    return attrs


# -------------------------------------------------------------------------------------------
# The driver


def _validate(cfg: CollectConfig) -> None:
    from tacbench.tasks import get_task

    get_task(cfg.task)
    if cfg.episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {cfg.episodes}")
    if cfg.workers < 1:
        raise ValueError(f"workers must be at least 1, got {cfg.workers}")
    if cfg.base_seed < 0:
        raise ValueError(f"base_seed must be >= 0, got {cfg.base_seed}")
    if cfg.max_attempts is not None and cfg.max_attempts < 1:
        raise ValueError(f"max_attempts must be at least 1, got {cfg.max_attempts}")
    if cfg.episode_timeout_s <= 0:
        raise ValueError(f"episode_timeout_s must be positive, got {cfg.episode_timeout_s}")
    if cfg.retries < 0:
        raise ValueError(f"retries must be >= 0, got {cfg.retries}")
    if cfg.backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {cfg.backend!r}")
    if not cfg.out:
        raise ValueError("out (the dataset directory) must be given")
    if not (np.isfinite(cfg.action_noise) and 0.0 <= cfg.action_noise <= 1.0):
        raise ValueError(f"action_noise must be a standard deviation in [0, 1] (normalised action units), "
                         f"got {cfg.action_noise}")
    _load_fn(cfg.episode_fn)


def dataset_meta(cfg: CollectConfig) -> dict[str, Any]:
    """The store metadata of a collection (builds one env to read its spaces and config)."""
    import mujoco

    import tacbench
    from tacbench.envs import make

    env = make(cfg.task, sensor=cfg.sensor, **dict(cfg.env_options))
    try:
        u = env.unwrapped
        task_cls = type(u.task)
        expert = (f"{task_cls.__module__}.{task_cls.__qualname__}.expert_action"
                  if cfg.episode_fn == DEFAULT_EPISODE_FN else cfg.episode_fn)
        doc = (task_cls.__doc__ or cfg.task).strip().splitlines()[0].strip()
        noise = ({"action_noise": {"sigma": float(cfg.action_noise), "distribution": "gaussian",
                                   "dims": arm_dims(env), "label": "expert's clean action"}}
                 if cfg.action_noise > 0 else {})
        return {
            **noise,
            "task": cfg.task,
            "task_description": doc,
            "sensor": cfg.sensor,
            "env_options": [[k, v] for k, v in cfg.env_options],
            "env_config": dataclasses.asdict(u.cfg),
            "features": features_from_space(env.observation_space, env.action_space),
            "action_low": env.action_space.low,
            "action_high": env.action_space.high,
            "fps": float(env.metadata["render_fps"]),
            "max_episode_steps": int(u.max_episode_steps),
            "base_seed": cfg.base_seed,
            "seed_rule": COLLECT_SEED_RULE,
            "stop_on_success": cfg.stop_on_success,
            "keep_failures": cfg.keep_failures,
            "expert": expert,
            "tacbench_version": tacbench.__version__,
            "mujoco_version": mujoco.__version__,
            "zarr_version": require("zarr", "the episode store (zarr v3)").__version__,
            "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
    finally:
        env.close()


def run(cfg: CollectConfig) -> dict[str, Any]:
    """Collect demonstrations into ``cfg.out`` (resuming what is there); returns a summary.

    Raises RuntimeError if some attempt kept failing (crash, hang or exception) after
    ``retries`` retries: the store then holds every other episode, and rerunning resumes.
    """
    _validate(cfg)
    meta = dataset_meta(cfg)
    from tacbench.envs.env import EnvConfig

    store = EpisodeStore.create_or_open(cfg.out, {**meta}, defaults={"env_config": dataclasses.asdict(EnvConfig())})
    if store.meta.get("keep_failures") != cfg.keep_failures:
        raise ValueError(f"{cfg.out} was collected with keep_failures={store.meta.get('keep_failures')}; "
                         "resume it with the same setting or choose another --out")
    n_target = cfg.episodes
    max_attempts = cfg.max_attempts or 2 * n_target + 10
    spec = {"task": cfg.task, "sensor": cfg.sensor, "env_options": [list(p) for p in cfg.env_options],
            "stop_on_success": cfg.stop_on_success, "keep_failures": cfg.keep_failures,
            "episode_fn": cfg.episode_fn, "features": store.features, "action_noise": cfg.action_noise}
    t_start = time.perf_counter()
    with store.lock():
        store.clean_tmp()
        done = {r.attempt: r for r in store.attempts()}
        for r in done.values():
            if r.seed != derive_seed(cfg.base_seed, r.attempt):
                raise ValueError(f"{r.path}: seed {r.seed} is not attempt {r.attempt}'s seed under base seed "
                                 f"{cfg.base_seed} (mixed store?)")
        bad = store.damaged()  # a resume builds on the stored episodes: check them first
        if bad:
            raise StoreError(damage_report(store.root, bad))
        resumed = len(done)
        tries: dict[int, int] = {}
        given_up: dict[int, str] = {}
        errors: list[dict[str, Any]] = []
        in_flight: set[int] = set()
        finished_now = 0

        def next_attempt() -> int | None:
            successes = 0
            for j in range(max_attempts):
                if successes >= n_target:
                    return None
                if j in done:
                    successes += done[j].success
                elif j not in in_flight and j not in given_up:
                    return j
            return None

        bar = None
        if cfg.progress:
            tqdm = require("tqdm", "progress bars").tqdm
            bar = tqdm(total=n_target, desc=f"collect {cfg.task}/{cfg.sensor}", unit="ep",
                       initial=min(n_target, sum(r.success for r in done.values())))

        def report(msg: str) -> None:
            (bar.write if bar is not None else lambda m: print(m, file=sys.stderr))(msg)

        # Process workers commit their episodes to the store; Ray tasks return them to the driver.
        root = str(store.root) if cfg.backend == "process" else None
        pool = open_pool(cfg.backend, cfg.workers, _attempt, spec, init=_Worker, timeout_s=cfg.episode_timeout_s,
                         ray_address=cfg.ray_address, purpose="the Ray collection backend")
        try:
            while True:
                while pool.free() > 0:
                    j = next_attempt()
                    if j is None:
                        break
                    pool.submit(j, (j, derive_seed(cfg.base_seed, j), root))
                    in_flight.add(j)
                if not in_flight:
                    break
                for ev in pool.wait(timeout=0.5):
                    in_flight.discard(ev.key)
                    if ev.ok:
                        if root is None:
                            store.commit(ev.key, ev.value[1], ev.value[0])
                        done[ev.key] = store._record(store.episode_path(ev.key))
                        finished_now += 1
                        if bar is not None:
                            bar.n = min(n_target, sum(r.success for r in done.values()))
                    else:
                        j = ev.key
                        tries[j] = tries.get(j, 0) + 1
                        retry = tries[j] <= cfg.retries
                        errors.append({"attempt": j, "seed": derive_seed(cfg.base_seed, j), "error": ev.error,
                                       "retried": retry})
                        report(f"attempt {j} (seed {derive_seed(cfg.base_seed, j)}): {ev.error}"
                               + ("; retrying with the same seed" if retry else "; giving up"))
                        if not retry:
                            given_up[j] = ev.error
                    if bar is not None:
                        n_done = len(done)
                        rate = sum(r.success for r in done.values()) / max(1, n_done)
                        minutes = (time.perf_counter() - t_start) / 60
                        bar.set_postfix(attempts=n_done, success=f"{rate:.0%}",
                                        ep_min=f"{finished_now / max(minutes, 1e-9):.1f}", refresh=False)
        finally:
            pool.close()
            if bar is not None:
                bar.refresh()
                bar.close()

        successes = sorted(j for j, r in done.items() if r.success)
        if len(successes) >= n_target:
            last = successes[n_target - 1]
            extra = sorted(j for j in done if j > last)
            store.remove_attempts(extra)
            for j in extra:
                done.pop(j)
        else:
            last = max_attempts - 1
        blocking = sorted(j for j in given_up if j <= last)
        wall = time.perf_counter() - t_start
        kept = [r for r in done.values() if r.stored]
        n_success = sum(r.success for r in done.values())
        summary = {
            "out": str(store.root), "task": cfg.task, "sensor": cfg.sensor, "target_episodes": n_target,
            "episodes": len(kept), "successes": n_success, "failures": len(done) - n_success,
            "attempts": len(done), "success_rate": n_success / max(1, len(done)),
            "target_met": n_success >= n_target, "resumed_attempts": resumed,
            "attempts_this_run": finished_now, "wall_s": wall,
            "episodes_per_min": finished_now / max(wall / 60, 1e-9),
            "errors": errors, "backend": cfg.backend, "workers": cfg.workers,
        }
        if blocking:
            raise RuntimeError(
                f"attempts {blocking} failed {cfg.retries + 1} times (last error: "
                f"{given_up[blocking[0]].strip().splitlines()[-1]}); the store keeps all "
                f"{len(kept)} finished episodes; rerun the same command to retry"
            )
        store.write_index({k: v for k, v in summary.items() if k not in ("errors", "wall_s", "episodes_per_min",
                                                                          "attempts_this_run", "resumed_attempts",
                                                                          "out")})
        store.clean_tmp(keep_dir=False)
        summary["complete"] = True
        return summary

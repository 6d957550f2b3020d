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
import json
import os
import signal
import socket
import sys
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tacbench._deps import require
from tacbench._ray import connect as connect_ray
from tacbench.data.store import (
    SEED_RULE,
    EpisodeStore,
    StoreError,
    commit_episode,
    damage_report,
    derive_seed,
    features_from_space,
)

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


ARM_DIMS = 6  # action dimensions perturbed by noise injection (not the gripper)
NOISE_STREAM = 0x4E4F495345  # mixes the episode seed into the noise generator's seed ("NOISE")


def run_expert_episode(env, seed: int, stop_on_success: bool = True,
                       action_noise: float = 0.0) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Roll out the privileged expert from ``env.reset(seed=seed)``; with ``action_noise`` > 0
    the env executes the expert's action plus Gaussian noise on the arm dimensions (see
    :class:`CollectConfig`) and ``action`` still holds the expert's clean action.

    Frame t holds the observation before action t, the action, the reward after it and the
    held-success flag after it. Returns ``(arrays, summary)``: arrays {obs key: (T, ...),
    "action": (T, 7) float32, "reward": (T,) float32, "success": (T,) bool}; summary with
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
    while t < horizon:
        action = u.expert_action()
        for key, b in buf.items():
            b[t] = obs[key]
        actions[t] = action
        if noise_rng is not None:
            executed = action.copy()
            executed[:ARM_DIMS] = np.clip(executed[:ARM_DIMS] + noise_rng.normal(0.0, action_noise, ARM_DIMS), -1, 1)
            action = executed.astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        rewards[t], success[t] = reward, info["success"]
        total += float(reward)
        t += 1
        unstable = bool(info["sim_unstable"])
        if unstable or terminated or truncated or (stop_on_success and info["success"]):
            break
    arrays = {**{k: b[:t] for k, b in buf.items()}, "action": actions[:t], "reward": rewards[:t], "success": success[:t]}
    summary = {"success": bool(info["success"]) and not unstable, "success_ever": bool(info["success_ever"]),
               "sim_unstable": unstable, "return": total, "steps": t}
    return arrays, summary


# -------------------------------------------------------------------------------------------
# Worker side (runs in worker processes and Ray workers)

_ENVS: dict[str, Any] = {}  # one env per worker process, reused across episodes


def _load_fn(path: str) -> Callable:
    module, _, name = path.partition(":")
    if not module or not name:
        raise ValueError(f"episode_fn must be 'module:function', got {path!r}")
    return getattr(importlib.import_module(module), name)


def _worker_env(spec: Mapping[str, Any]):
    key = json.dumps([spec["task"], spec["sensor"], spec["env_options"]], sort_keys=True, default=str)
    if key not in _ENVS:
        from tacbench.envs import make

        for env in _ENVS.values():
            env.close()
        _ENVS.clear()
        _ENVS[key] = make(spec["task"], sensor=spec["sensor"], **dict(spec["env_options"]))
    return _ENVS[key]


def _do_attempt(spec: Mapping[str, Any], attempt: int, seed: int, root: str | None):
    """Run one attempt. With ``root`` the worker commits the episode to the store itself and
    returns the summary; without, it returns ``(summary, arrays or None)`` for the driver."""
    start = time.perf_counter()
    env = _worker_env(spec)
    noise = {"action_noise": spec["action_noise"]} if spec.get("action_noise", 0.0) > 0 else {}
    arrays, summary = _load_fn(spec["episode_fn"])(env, seed, spec["stop_on_success"], **noise)
    keep = summary["success"] or spec["keep_failures"]
    attrs = {"attempt": attempt, "seed": seed, **summary, "wall_s": time.perf_counter() - start,
             "worker": f"{socket.gethostname()}:{os.getpid()}"}
    if root is None:
        return attrs, (arrays if keep else None)
    commit_episode(Path(root), attempt, arrays if keep else None, attrs, spec["features"])
    return attrs


def _die_with_parent() -> None:
    """Linux: have the kernel kill this worker when the collecting process dies, so no orphan
    keeps writing into a store that a rerun is resuming."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


def _process_worker(conn, spec: Mapping[str, Any], root: str) -> None:
    _die_with_parent()
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        try:
            conn.send(("ok", _do_attempt(spec, job[0], job[1], root)))
        except Exception:
            conn.send(("error", traceback.format_exc(limit=8)))


def _ray_attempt(spec, attempt, seed):
    return _do_attempt(spec, attempt, seed, None)


# -------------------------------------------------------------------------------------------
# Executors: submit (attempt, seed) jobs, report finished ones, kill hung ones


@dataclass
class _Event:
    attempt: int
    ok: bool
    attrs: dict[str, Any] | None = None
    arrays: dict[str, np.ndarray] | None = None
    error: str = ""
    driver_commits: bool = False


_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


class _ProcessPool:
    """``n`` worker processes (spawned), each running one attempt at a time."""

    def __init__(self, n: int, spec: Mapping[str, Any], root: Path, timeout_s: float):
        import multiprocessing as mp

        self._ctx = mp.get_context("spawn")
        self._spec, self._root, self._timeout = dict(spec), str(root), timeout_s
        self._slots: list[dict[str, Any]] = [self._start() for _ in range(n)]

    def _start(self) -> dict[str, Any]:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=_process_worker, args=(child, self._spec, self._root), daemon=True)
        # One BLAS thread per worker unless the user chose otherwise: W workers already fill the
        # cores, and the tactile renderer's small matrix products slow down 2-3x when OpenBLAS
        # threads oversubscribe them (benchmarks/RESULTS.md, bench_touch).
        added = [k for k in _THREAD_VARS if k not in os.environ]
        os.environ.update({k: "1" for k in added})
        try:
            proc.start()
        finally:
            for k in added:
                os.environ.pop(k, None)
        child.close()
        return {"proc": proc, "conn": parent, "job": None, "t0": 0.0}

    def free(self) -> int:
        return sum(s["job"] is None for s in self._slots)

    def submit(self, attempt: int, seed: int) -> None:
        slot = next(s for s in self._slots if s["job"] is None)
        slot["conn"].send((attempt, seed))
        slot["job"], slot["t0"] = attempt, time.monotonic()

    def _restart(self, i: int) -> None:
        s = self._slots[i]
        if s["proc"].is_alive():
            s["proc"].kill()
        s["proc"].join(5)
        s["conn"].close()
        self._slots[i] = self._start()

    def wait(self, timeout: float) -> list[_Event]:
        from multiprocessing.connection import wait

        busy = [s for s in self._slots if s["job"] is not None]
        if not busy:
            return []
        waitables = [s["conn"] for s in busy] + [s["proc"].sentinel for s in busy]
        ready = set(wait(waitables, timeout))
        events = []
        for i, s in enumerate(self._slots):
            if s["job"] is None:
                continue
            attempt = s["job"]
            if s["conn"] in ready or s["conn"].poll():
                try:
                    status, payload = s["conn"].recv()
                except (EOFError, OSError):
                    status, payload = "crash", None
                if status == "ok":
                    events.append(_Event(attempt, True, attrs=payload))
                    s["job"] = None
                    continue
                if status == "error":
                    events.append(_Event(attempt, False, error=f"episode raised:\n{payload}"))
                    s["job"] = None
                    continue
            if not s["proc"].is_alive():
                code = s["proc"].exitcode
                events.append(_Event(attempt, False, error=f"worker process died (exit code {code})"))
                self._restart(i)
            elif time.monotonic() - s["t0"] > self._timeout:
                events.append(_Event(attempt, False, error=f"episode timed out after {self._timeout:g} s; worker killed"))
                self._restart(i)
        return events

    def close(self) -> None:
        for s in self._slots:
            try:
                if s["job"] is None and s["proc"].is_alive():
                    s["conn"].send(None)
            except OSError:
                pass
        for s in self._slots:
            s["proc"].join(2)
            if s["proc"].is_alive():
                s["proc"].kill()
                s["proc"].join(2)
            s["conn"].close()


class _RayPool:
    """Ray tasks (one attempt each) on the connected cluster; the driver writes the store."""

    def __init__(self, n: int, spec: Mapping[str, Any], address: str, timeout_s: float):
        self.ray, self._owns = connect_ray(address, n, "the Ray collection backend")
        ray = self.ray
        self._n, self._timeout = n, timeout_s
        self._spec = ray.put(dict(spec))
        self._fn = ray.remote(num_cpus=1, max_retries=0)(_ray_attempt)
        self._refs: dict[Any, tuple[int, float]] = {}

    def free(self) -> int:
        return self._n - len(self._refs)

    def submit(self, attempt: int, seed: int) -> None:
        self._refs[self._fn.remote(self._spec, attempt, seed)] = (attempt, time.monotonic())

    def wait(self, timeout: float) -> list[_Event]:
        ray = self.ray
        if not self._refs:
            return []
        ready, _ = ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        events = []
        for ref in ready:
            attempt, _t0 = self._refs.pop(ref)
            try:
                attrs, arrays = ray.get(ref)
                events.append(_Event(attempt, True, attrs=attrs, arrays=arrays, driver_commits=True))
            except Exception as err:  # RayTaskError, WorkerCrashedError, ...
                events.append(_Event(attempt, False, error=f"Ray task failed: {type(err).__name__}: {err}"))
        now = time.monotonic()
        for ref, (attempt, t0) in list(self._refs.items()):
            if now - t0 > self._timeout:
                ray.cancel(ref, force=True)
                self._refs.pop(ref)
                events.append(_Event(attempt, False, error=f"Ray task timed out after {self._timeout:g} s; cancelled"))
        return events

    def close(self) -> None:
        for ref in list(self._refs):
            self.ray.cancel(ref, force=True)
        self._refs.clear()
        if self._owns:
            self.ray.shutdown()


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
    if cfg.backend not in ("process", "ray"):
        raise ValueError(f"backend must be 'process' or 'ray', got {cfg.backend!r}")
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
                                   "dims": list(range(ARM_DIMS)), "label": "expert's clean action"}}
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
            "seed_rule": SEED_RULE,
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
    store = EpisodeStore.create_or_open(cfg.out, {**meta})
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

        pool = (_ProcessPool(cfg.workers, spec, store.root, cfg.episode_timeout_s) if cfg.backend == "process"
                else _RayPool(cfg.workers, spec, cfg.ray_address, cfg.episode_timeout_s))
        try:
            while True:
                while pool.free() > 0:
                    j = next_attempt()
                    if j is None:
                        break
                    pool.submit(j, derive_seed(cfg.base_seed, j))
                    in_flight.add(j)
                if not in_flight:
                    break
                for ev in pool.wait(timeout=0.5):
                    in_flight.discard(ev.attempt)
                    if ev.ok:
                        if ev.driver_commits:
                            store.commit(ev.attempt, ev.arrays, ev.attrs)
                        done[ev.attempt] = store._record(store.episode_path(ev.attempt))
                        finished_now += 1
                        if bar is not None:
                            bar.n = min(n_target, sum(r.success for r in done.values()))
                    else:
                        tries[ev.attempt] = tries.get(ev.attempt, 0) + 1
                        retry = tries[ev.attempt] <= cfg.retries
                        errors.append({"attempt": ev.attempt, "seed": derive_seed(cfg.base_seed, ev.attempt),
                                       "error": ev.error, "retried": retry})
                        report(f"attempt {ev.attempt} (seed {derive_seed(cfg.base_seed, ev.attempt)}): {ev.error}"
                               + ("; retrying with the same seed" if retry else "; giving up"))
                        if not retry:
                            given_up[ev.attempt] = ev.error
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

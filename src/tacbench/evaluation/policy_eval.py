"""Closed-loop evaluation of a trained policy: ``run(EvalConfig)`` / ``tacbench eval``.

Frozen seed protocol (``PROTOCOL = "tacbench-eval-v2"``), so results of different users are
comparable:

* Evaluation seed ``s`` (``s = 0 .. seeds-1``), episode ``e`` (``e = 0 .. episodes-1``) resets
  the env with ``eval_env_seed(s, e) = numpy.random.SeedSequence([EVAL_SEED_ENTROPY, s,
  e]).generate_state(1, uint32)[0]``, with the fixed constant ``EVAL_SEED_ENTROPY``. Collection
  seeds attempt ``j`` with ``SeedSequence([base_seed, j])`` (two entropy words): the evaluation
  entropy has three words and a constant prefix, so the two streams are independent hashes
  and do not coincide except by a 2^-32 chance per pair. ``run`` additionally counts overlaps
  with the seeds of the run's training store (``train_seed_overlap`` in the results).
* The policy's sampling seed (the DDIM initial noise, ``RunnerConfig.seed``) of episode ``e`` of
  seed ``s`` is ``eval_policy_seed(s, e)`` (``SeedSequence([POLICY_SEED_ENTROPY, s, e])``), and
  the runner is rebuilt with it at the start of the episode, so the episodes of a seed are
  independent given the model. (Protocol v1, ``tacbench-eval-v1``, reseeded the sampler with
  ``s`` at every episode: a seed's episodes shared one noise sequence and the per-seed rates
  spread more than binomial noise allows. v1 files stay readable; reports label them.)
* Every episode runs to ``max_steps`` (default: the task's episode length) or until the env
  terminates, truncates or becomes unstable; actions are clipped to the action space.
  ``success_at_end`` is ``info["success"]`` after the last step (false if the simulation became
  unstable), ``success_ever`` is ``info["success_ever"]``.
* An episode is a pure function of (run, task, sensor, env options, s, e), so the results do
  not depend on the number of worker processes.

Statistics, for ``success_at_end`` and ``success_ever``: per-seed success rates r_1..r_n; the
mean and the sample standard deviation (ddof=1; 0 for n=1) over seeds; the 95% confidence
interval over seeds is the normal-approximation t-interval over the per-seed rates, mean +-
t_{0.975, n-1} * std / sqrt(n), clipped to [0, 1] (``None`` for a single seed); and, under
``pooled``, the successes over all episodes with their Wilson 95% score interval.

Episodes run in worker processes (``backend="process"``: spawned locally, as in collection)
or as Ray tasks (``backend="ray"``: one episode per task on a running cluster, or a private
one on 127.0.0.1 with ``ray_address="local"``), each with one BLAS thread and ``threads`` torch
threads (default 1: ``workers`` processes fill the cores). Results are gathered in job order,
so both backends give the same results file (less the worker ids and the wall time). An episode
that runs longer than ``episode_timeout_s`` stops the evaluation with an error naming it
(nothing is counted for it). The results record the machine (``machine``: CPU model, cores).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tacbench._deps import require
from tacbench._io import atomic_write_text
from tacbench._protocol import (  # noqa: F401  (re-exported: the protocol of `tacbench eval`)
    CI_METHOD,
    EVAL_SEED_ENTROPY,
    EVAL_SEED_RULE,
    POLICY_SEED_RULE,
    POOLED_CI_METHOD,
    eval_env_seed,
    eval_policy_seed,
    pooled_stats,
    seed_stats,
    t_quantile_975,
)
from tacbench.jobs import BACKENDS, JobError, machine_info, open_pool, run_ordered

PROTOCOL = "tacbench-eval-v2"
PROTOCOL_V1 = "tacbench-eval-v1"  # sampler reseeded with the seed index at every episode (readable, labelled)
PROTOCOLS = (PROTOCOL, PROTOCOL_V1)
_CORRUPT_MODES = ("zero", "noise")
@dataclass(frozen=True)
class EvalConfig:
    """Attributes:
        run: training run directory (``tacbench train --out``).
        task: task to evaluate on (default: the task of the run's training data).
        sensor: tactile sensor (default: the run's training data's).
        episodes: episodes per evaluation seed (the paper: 50).
        seeds: evaluation seeds (the paper: 3); episode e of seed s samples the policy with
            ``eval_policy_seed(s, e)``.
        workers: worker processes (spawned; one BLAS thread each).
        threads: torch intra-op threads per worker (default 1: ``workers`` processes already
            fill the cores; more threads beside another job oversubscribe them).
        max_steps: control steps per episode (default: the task's episode length); the env's
            time limit is set to it, so it may also exceed the task's.
        video_episodes: episodes per seed (the first ones) written as videos (camera +
            tactile panels); 0 for none.
        out: results JSON path (default: ``RUN/eval_<task>_<sensor>.json``); videos go to the
            folder ``<out stem>_videos`` beside it.
        device: torch device of the policy.
        corrupt: test-time stream corruption, (modality, ``zero`` | ``noise``) pairs, passed
            to ``RunnerConfig.corrupt``.
        n_action_steps: actions executed per sampled chunk (default: the run's
            ``TrainConfig.n_action_steps``, chosen per preset; capped at the chunk's future part).
        env_options: ``tacbench.make`` keyword arguments as (name, value) pairs (default:
            those the training data was collected with).
        backend: ``"process"`` (local worker processes) or ``"ray"`` (Ray tasks).
        ray_address: Ray cluster (``"auto"``: the running one; ``"local"``: a private one on
            127.0.0.1, shut down afterwards).
        episode_timeout_s: seconds an episode may take before the evaluation stops with an
            error (None: no limit).
        progress: show a progress bar (episodes, running success rate).
        checkpoint: the run's checkpoint to evaluate, a directory name under
            ``RUN/checkpoints`` such as ``step_0002000`` (default: the latest), e.g. for a
            learning curve.
    """

    run: str = ""
    task: str | None = None
    sensor: str | None = None
    episodes: int = 50
    seeds: int = 3
    workers: int = 1
    threads: int = 1
    max_steps: int | None = None
    video_episodes: int = 1
    out: str | None = None
    device: str = "cpu"
    corrupt: tuple[tuple[str, str], ...] = ()
    n_action_steps: int | None = None
    env_options: tuple[tuple[str, Any], ...] | None = None
    backend: str = "process"
    ray_address: str = "auto"
    episode_timeout_s: float | None = None
    progress: bool = True
    checkpoint: str | None = None

    def __post_init__(self) -> None:
        if not self.run:
            raise ValueError("EvalConfig.run (a training run directory) must be given")
        for name in ("episodes", "seeds", "workers", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"EvalConfig.{name} must be at least 1, got {getattr(self, name)}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"EvalConfig.max_steps must be at least 1, got {self.max_steps}")
        if self.video_episodes < 0:
            raise ValueError(f"EvalConfig.video_episodes must be >= 0, got {self.video_episodes}")
        if self.n_action_steps is not None and self.n_action_steps < 1:
            raise ValueError(f"EvalConfig.n_action_steps must be at least 1, got {self.n_action_steps}")
        if self.backend not in BACKENDS:
            raise ValueError(f"EvalConfig.backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.episode_timeout_s is not None and not self.episode_timeout_s > 0:
            raise ValueError(f"EvalConfig.episode_timeout_s must be > 0 or None, got {self.episode_timeout_s}")
        for pair in self.corrupt:
            if len(pair) != 2 or pair[1] not in _CORRUPT_MODES:
                raise ValueError(f"EvalConfig.corrupt entries must be (modality, 'zero'|'noise'), got {pair!r}")


# -------------------------------------------------------------------------------------------
# Resolving the run


def _tuple_options(pairs) -> tuple[tuple[str, Any], ...]:
    def fix(v):
        return tuple(fix(x) for x in v) if isinstance(v, list) else v

    return tuple((str(k), fix(v)) for k, v in pairs)


def _variant_label(policy: str, policy_cfg, corrupt, available: tuple[str, ...] | None = None) -> str:
    """The architecture column of the report: policy name plus its ablation switches. A
    dropped modality is tagged only if the training data had it (``available``: the modalities
    of the run's feature spec), so a camera-less store's touch ablation reads ``-touch``."""
    from tacbench.policies.config import MODALITIES

    tags = []
    mods = tuple(getattr(policy_cfg, "modalities", MODALITIES))
    tags += [f"-{m}" for m in MODALITIES if m not in mods and (available is None or m in available)]
    if getattr(policy_cfg, "gates", True) is False:
        tags.append("no-gates")
    if getattr(policy_cfg, "freeze_experts", False):
        tags.append("frozen-experts")
    tags += [f"{m}={mode}" for m, mode in corrupt]
    return policy + (f" ({', '.join(tags)})" if tags else "")


def _resolve(cfg: EvalConfig) -> dict[str, Any]:
    """Everything the workers need, read from the run directory and its training store."""
    run = Path(cfg.run)
    if not run.is_dir():
        raise ValueError(f"run directory {cfg.run} does not exist")
    if not (run / "config.json").is_file():
        raise ValueError(f"{cfg.run} is not a training run (no config.json)")
    from tacbench.rl.ppo import is_rl_run

    if is_rl_run(run):
        return _resolve_rl(cfg, run)
    from tacbench.policies.checkpoint import load_policy

    _, info = load_policy(run, device="cpu", checkpoint=cfg.checkpoint)
    train_cfg, spec = info["train_cfg"], info["spec"]
    meta, train_seeds = {}, set()
    try:
        from tacbench.data.store import EpisodeStore

        store = EpisodeStore.open(train_cfg.data)
        meta = dict(store.meta)
        train_seeds = {int(r.seed) for r in store.attempts()}
    except (OSError, ValueError, KeyError):  # the training store may have moved; then task and sensor must be given
        meta = {}
    task = cfg.task or meta.get("task")
    sensor = cfg.sensor or meta.get("sensor")
    if not task or not sensor:
        raise ValueError(f"cannot read the training task/sensor of {cfg.run} (store {train_cfg.data!r} not found); "
                         "pass task and sensor explicitly")
    from tacbench.tasks import get_task

    get_task(task)  # ValueError listing the valid tasks
    env_options = (_tuple_options(meta.get("env_options", [])) if cfg.env_options is None
                   else _tuple_options(cfg.env_options))
    from tacbench.policies.runner import default_n_action_steps

    n_act = (cfg.n_action_steps if cfg.n_action_steps is not None
             else default_n_action_steps(spec, train_cfg.n_action_steps))
    mods = {m for m, _ in cfg.corrupt}
    from tacbench.policies.encoders import modality_keys

    unknown = sorted(mods - set(modality_keys(spec)))
    if unknown:
        raise ValueError(f"cannot corrupt {unknown}: the policy's modalities are {sorted(modality_keys(spec))}")

    from tacbench.envs import make

    env = make(task, sensor=sensor, **dict(env_options))
    try:
        missing = [k for k in spec.obs if k not in env.observation_space.spaces]
        if missing:
            raise ValueError(f"{task} with sensor {sensor} does not observe {missing}, which the policy "
                             f"{train_cfg.policy} in {cfg.run} was trained on")
        max_steps = cfg.max_steps or int(env.unwrapped.max_episode_steps)
        fps = float(env.metadata["render_fps"])
    finally:
        env.close()
    out = Path(cfg.out) if cfg.out else run / f"eval_{task}_{sensor}.json"
    return {"run": str(run), "task": task, "sensor": sensor, "env_options": [list(p) for p in env_options],
            "policy": train_cfg.policy,
            "label": _variant_label(train_cfg.policy, train_cfg.policy_cfg, cfg.corrupt,
                                    tuple(m for m, keys in modality_keys(spec).items() if keys)),
            "checkpoint_step": info["step"], "max_steps": max_steps, "fps": fps, "n_action_steps": n_act,
            "corrupt": [list(p) for p in cfg.corrupt], "device": cfg.device, "out": str(out),
            "video_dir": str(out.with_name(out.stem + "_videos")), "train_seeds": train_seeds, "kind": "policy"}


def _resolve_rl(cfg: EvalConfig, run: Path) -> dict[str, Any]:
    """:func:`_resolve` for a PPO run (``tacbench rl train``): its task, sensor and env options."""
    from tacbench.envs import make
    from tacbench.rl.ppo import PPOAgent, env_options

    if cfg.corrupt:
        raise ValueError("stream corruption (--corrupt) applies to the imitation policies, not to an RL run")
    agent = PPOAgent(run, cfg.checkpoint)
    task, sensor = cfg.task or agent.cfg.task, cfg.sensor or agent.cfg.sensor
    options = env_options(sensor) if cfg.env_options is None else dict(_tuple_options(cfg.env_options))
    env = make(task, sensor=sensor, **options)
    try:
        max_steps = cfg.max_steps or int(env.unwrapped.max_episode_steps)
        fps = float(env.metadata["render_fps"])
    finally:
        env.close()
    out = Path(cfg.out) if cfg.out else run / f"eval_{task}_{sensor}.json"
    return {"run": str(run), "task": task, "sensor": sensor, "env_options": [list(p) for p in options.items()],
            "policy": "ppo", "label": agent.cfg.label, "checkpoint_step": agent.step, "max_steps": max_steps,
            "fps": fps, "n_action_steps": 1, "corrupt": [], "device": "cpu", "out": str(out),
            "video_dir": str(out.with_name(out.stem + "_videos")), "train_seeds": set(), "kind": "rl"}


# -------------------------------------------------------------------------------------------
# Worker side

class _Worker:
    """An evaluation worker's context: the policy (or RL agent) and the env, loaded once per
    process."""

    def __init__(self, spec: dict[str, Any]):
        import torch

        from tacbench.envs import make

        torch.set_num_threads(int(spec.get("threads", 1)))
        self.spec = spec
        if spec["kind"] == "rl":
            from tacbench.rl.ppo import PPOAgent

            self.agent = PPOAgent(spec["run"], spec.get("checkpoint"))
        else:
            from tacbench.policies.checkpoint import load_policy

            self.policy, self.info = load_policy(spec["run"], device=spec["device"], checkpoint=spec.get("checkpoint"))
        # The env truncates at max_steps, not at the task's limit, so a longer --max-steps is honoured.
        options = {**dict(_tuple_options(spec["env_options"])), "max_episode_steps": spec["max_steps"]}
        self.env = make(spec["task"], sensor=spec["sensor"], **options)

    def runner(self, seed: int):
        """The acting object of an episode whose policy sampling seed is ``seed``: ``reset()``,
        ``act(obs)``."""
        if self.spec["kind"] == "rl":
            return self.agent  # deterministic: the Gaussian's mean
        from tacbench.policies.runner import PolicyRunner, RunnerConfig

        spec = self.spec
        return PolicyRunner(self.policy, self.info["spec"], self.info["normalizer"],
                            RunnerConfig(n_action_steps=spec["n_action_steps"], seed=seed,
                                         corrupt=tuple(tuple(p) for p in spec["corrupt"]), device=spec["device"]))

    def close(self) -> None:
        self.env.close()


def _scalars(info: dict[str, Any]) -> dict[str, Any]:
    """The scalar entries of the last step's ``info`` (the task's metrics, e.g. ball sorting's
    ``n_sorted``), as JSON numbers and booleans."""
    out: dict[str, Any] = {}
    for k, v in info.items():
        if isinstance(v, (bool, np.bool_)):
            out[k] = bool(v)
        elif isinstance(v, (int, np.integer)):
            out[k] = int(v)
        elif isinstance(v, (float, np.floating)) and np.isfinite(v):
            out[k] = float(v)
    return out


def _episode(worker: _Worker, job: tuple[int, int, bool]) -> dict[str, Any]:
    """Run episode ``e`` of evaluation seed ``s`` (optionally recording a video)."""
    from tacbench.video import compose_frame, write_video

    s, e, record = job
    spec, env = worker.spec, worker.env
    policy_seed = eval_policy_seed(s, e)
    runner = worker.runner(policy_seed)
    seed = eval_env_seed(s, e)
    obs, inf = env.reset(seed=seed)
    runner.reset()
    low, high = env.action_space.low, env.action_space.high
    # A policy without the camera (e.g. the visible-state recipe) still gets a camera view in
    # its videos: the env renders one for the video only.
    view = (lambda o: compose_frame(o, None if "rgb" in o else env.render())) if record else None
    frames = [view(obs)] if record else None
    total, steps, unstable = 0.0, 0, False
    for _ in range(spec["max_steps"]):
        action = np.clip(runner.act(obs), low, high)
        obs, reward, terminated, truncated, inf = env.step(action)
        total += float(reward)
        steps += 1
        if record:
            frames.append(view(obs))
        unstable = bool(inf.get("sim_unstable", False))
        if terminated or truncated or unstable:
            break
    ep = {"seed_index": s, "episode": e, "env_seed": seed,
          "policy_seed": policy_seed if spec["kind"] == "policy" else None,
          "success": bool(inf["success"]) and not unstable, "success_ever": bool(inf["success_ever"]),
          "sim_unstable": unstable, "steps": steps, "return": total, "final_info": _scalars(inf), "video": None,
          "worker": os.getpid()}
    if record:
        path = Path(spec["video_dir"]) / f"seed{s}_ep{e:03d}.mp4"
        ep["video"] = str(write_video(frames, path, fps=spec["fps"]))
    return ep


def _failure(job: tuple[int, int, bool], outcome, timeout: float | None) -> str:
    s, e, _ = job
    what = f"evaluation episode {e} of seed {s} (env seed {eval_env_seed(s, e)})"
    if outcome.kind == "timeout":
        return f"{what} ran longer than {timeout:g} s; stopped (raise EvalConfig.episode_timeout_s / --timeout)"
    if outcome.kind == "died":
        return f"{what}: its worker process died ({outcome.error}); rerun to retry"
    return f"{what} failed: {outcome.error}"


# -------------------------------------------------------------------------------------------
# The driver


def _stats(by_seed: list[list[dict[str, Any]]], key: str) -> dict[str, Any]:
    """Per-seed rates with their t-interval, and the pooled episodes with their Wilson interval."""
    stats = seed_stats([float(np.mean([ep[key] for ep in eps])) for eps in by_seed])
    stats["pooled"] = pooled_stats([bool(ep[key]) for eps in by_seed for ep in eps])
    return stats


def run(cfg: EvalConfig) -> dict[str, Any]:
    """Evaluate the policy of ``cfg.run``; writes and returns the results (see the module
    docstring for the protocol and the statistics)."""
    if cfg.video_episodes:
        require("imageio", "episode videos (or set video_episodes=0)")
        require("imageio_ffmpeg", "mp4 episode videos (or set video_episodes=0)")
    tqdm = require("tqdm", "progress bars").tqdm if cfg.progress else None
    res = _resolve(cfg)
    train_seeds = res.pop("train_seeds")
    spec = {k: res[k] for k in ("run", "task", "sensor", "env_options", "device", "max_steps", "fps",
                                 "n_action_steps", "corrupt", "video_dir", "kind")}
    spec["checkpoint"] = cfg.checkpoint
    spec["threads"] = cfg.threads
    jobs = [(s, e, e < cfg.video_episodes) for s in range(cfg.seeds) for e in range(cfg.episodes)]
    t0 = time.perf_counter()
    episodes: list[dict[str, Any]] = []
    bar = (tqdm(total=len(jobs), desc=f"eval {res['label']} on {res['task']}/{res['sensor']}", unit="ep")
           if tqdm else None)
    pool = open_pool(cfg.backend, cfg.workers, _episode, spec, init=_Worker, timeout_s=cfg.episode_timeout_s,
                     ray_address=cfg.ray_address, purpose="the Ray evaluation backend")
    try:
        for ep in run_ordered(pool, jobs, describe=lambda i, o: _failure(jobs[i], o, cfg.episode_timeout_s)):
            episodes.append(ep)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(success=f"{np.mean([x['success'] for x in episodes]):.0%}", refresh=False)
    except JobError as err:
        raise RuntimeError(str(err)) from None
    finally:
        pool.close()
        if bar is not None:
            bar.close()

    by_seed = [[ep for ep in episodes if ep["seed_index"] == s] for s in range(cfg.seeds)]
    results = {
        "protocol": PROTOCOL,
        "seed_rule": EVAL_SEED_RULE,
        "policy_seed_rule": (POLICY_SEED_RULE if res["kind"] == "policy"
                             else "none: the PPO policy acts with its Gaussian's mean"),
        "ci_method": CI_METHOD,
        "pooled_ci_method": POOLED_CI_METHOD,
        "task": res["task"], "sensor": res["sensor"], "policy": res["policy"], "label": res["label"],
        "run": res["run"], "checkpoint_step": res["checkpoint_step"], "env_options": res["env_options"],
        "corrupt": res["corrupt"], "n_action_steps": res["n_action_steps"], "max_steps": res["max_steps"],
        "episodes_per_seed": cfg.episodes, "seeds": cfg.seeds, "workers": cfg.workers, "threads": cfg.threads,
        "backend": cfg.backend, "machine": machine_info(),
        "success_at_end": _stats(by_seed, "success"),
        "success_ever": _stats(by_seed, "success_ever"),
        "mean_episode_length": float(np.mean([ep["steps"] for ep in episodes])),
        "mean_return": float(np.mean([ep["return"] for ep in episodes])),
        "train_seed_overlap": sum(ep["env_seed"] in train_seeds for ep in episodes),
        "videos": [ep["video"] for ep in episodes if ep["video"]],
        "episodes": episodes,
        "wall_s": time.perf_counter() - t0,
    }
    out = Path(res["out"])
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(results, indent=2))
    results["out"] = str(out)
    return results

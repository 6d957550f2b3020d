"""The world-model protocol (paper section 3.3): ``run(WMEvalConfig)`` / ``tacbench wm eval``.

Three measurements, each written to one results JSON (``protocol: tacbench-wm-v1``):

* **FVD** (and a tactile Frechet distance): on ``fvd_clips`` windows of ``clip_len`` frames from
  the world model's *held-out* episodes, the real camera frames (at the model's training
  resolution) against the model's action-conditioned rollout from the window's first frame
  under the recorded actions. Both sets go through the same I3D preprocessing (upsampled to
  224x224). Prediction videos (real | imagined, camera and tactile) are written for a few.
* **CLRS** (closed-loop rollout success): at every control step the world model imagines a goal
  ``W(v_t, tau_t) -> (v_g, tau_g)``, the inverse-dynamics model decodes ``I(v_t, tau_t, v_g,
  tau_g) -> a_t`` and ``a_t`` is executed in the simulator; success as in ``tacbench eval``.
* **Reachability gain** R = S_opt - S_base with the pretrained policy as proposal: at every step
  ``candidates`` (M = 16) action sequences are sampled from the policy; each is rolled through
  the action-conditioned world model over ``plan_horizon`` steps; the one whose predicted final
  camera frame is closest (MSE) to the goal image v* (the final camera frame of the expert's
  successful rollout from the same initial state) is chosen and its first action executed.
  S_base runs the same loop with one sample and no world model (the policy alone, re-sampled
  at every step), so the gain measures the selection only.

Episodes use the frozen evaluation seeds of ``tacbench eval`` (``eval_env_seed``); the goal
image's expert rollout uses the same env seed. Episodes whose expert fails to give a goal image
are skipped for R and counted (``skipped_no_goal``).

The closed loops take pluggable parts so that oracles can be tested: a goal provider for CLRS
(``ExpertGoals``: the true observation k steps ahead on the expert's rollout) and a final-frame
predictor for reachability (``SimulatorPredictor``: the simulator itself from a saved state).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tacbench._deps import require
from tacbench._protocol import eval_env_seed, seed_stats

torch = require("torch", "the world-model protocol")

PROTOCOL = "tacbench-wm-v1"
METRICS = ("fvd", "clrs", "reachability")


@dataclass(frozen=True)
class WMEvalConfig:
    """Attributes:
        model: world-model run directory (``tacbench wm train --out``).
        idm: inverse-dynamics run (needed for ``clrs``).
        policy: policy run (needed for ``reachability``).
        task, sensor: default: those of the world model's training data.
        metrics: which of ``fvd``, ``clrs``, ``reachability`` to measure.
        episodes: closed-loop episodes per evaluation seed; seeds: evaluation seeds.
        candidates: M, sampled action sequences per planning step (paper: 16).
        plan_horizon: H of the planner (default: the world model's training horizon).
        fvd_clips, clip_len: FVD windows from the held-out episodes.
        videos: prediction videos to write; max_steps: default the task's episode length.
        out: results JSON; device: torch device; progress: progress bars.
    """

    model: str = ""
    idm: str | None = None
    policy: str | None = None
    task: str | None = None
    sensor: str | None = None
    metrics: tuple[str, ...] = METRICS
    episodes: int = 50
    seeds: int = 1
    candidates: int = 16
    plan_horizon: int | None = None
    fvd_clips: int = 32
    clip_len: int = 16
    videos: int = 2
    max_steps: int | None = None
    out: str = ""
    device: str = "cpu"
    progress: bool = True

    def __post_init__(self) -> None:
        if not self.model:
            raise ValueError("WMEvalConfig.model (a world-model run directory) must be given")
        bad = [m for m in self.metrics if m not in METRICS]
        if bad:
            raise ValueError(f"unknown metrics {bad}; choose from {METRICS}")
        if "clrs" in self.metrics and not self.idm:
            raise ValueError("CLRS needs an inverse-dynamics run (idm=..., `tacbench wm train --model idm`)")
        if "reachability" in self.metrics and not self.policy:
            raise ValueError("the reachability gain needs a policy run (policy=..., `tacbench train`)")
        for name in ("episodes", "seeds", "candidates", "fvd_clips"):
            if getattr(self, name) < 1:
                raise ValueError(f"WMEvalConfig.{name} must be at least 1, got {getattr(self, name)}")
        if self.clip_len < 9:
            raise ValueError(f"clip_len must be at least 9 frames (I3D), got {self.clip_len}")


# --------------------------------------------------------------------------------------------
# Observations -> model inputs


def frames_from_obs(obs: Mapping[str, np.ndarray], spec, normalizer, device="cpu") -> dict[str, Any]:
    """An env observation as a batch of one, in the layout the model's dataset served."""
    from tacbench.policies.runner import frame_to_tensor

    return {k: torch.from_numpy(frame_to_tensor(spec, normalizer, k, obs[k]))[None].to(device) for k in spec.obs}


def success_stats(episodes: list[dict[str, Any]], seeds: int) -> dict[str, Any]:
    """Mean, std and 95% t-interval over seeds of the per-seed success rates (as ``tacbench eval``)."""
    rates = [float(np.mean([e["success"] for e in episodes if e["seed_index"] == s] or [0.0])) for s in range(seeds)]
    return seed_stats(rates)


# --------------------------------------------------------------------------------------------
# CLRS


def expert_rollout(env, env_seed: int) -> tuple[list[dict[str, np.ndarray]], bool]:
    """The expert's observations from ``env_seed`` (reset frame first) and its success."""
    obs, info = env.reset(seed=env_seed)
    frames = [obs]
    for _ in range(env.unwrapped.max_episode_steps):
        obs, _, term, trunc, info = env.step(env.unwrapped.expert_action())
        frames.append(obs)
        if term or trunc:
            break
    return frames, bool(info["success"])


class ExpertGoals:
    """Oracle goal model: the true observation ``k`` steps ahead on the expert's rollout from the
    same env seed (held at its last frame once the expert is done), rolled out in ``env`` (a
    second env, not the one being controlled)."""

    def __init__(self, env, k: int):
        self.env, self.k = env, k
        self.obs: list[dict[str, np.ndarray]] = []

    def reset(self, env_seed: int) -> None:
        self.obs, _ = expert_rollout(self.env, env_seed)

    def __call__(self, obs, t: int) -> dict[str, np.ndarray]:
        return self.obs[min(t + self.k, len(self.obs) - 1)]


class ModelGoals:
    """The world model's goal imagination ``W(v_t, tau_t) -> (v_g, tau_g)`` (returns tensors)."""

    def __init__(self, wm, info, device="cpu"):
        self.wm, self.info, self.device = wm, info, device

    def reset(self, env_seed: int) -> None:
        pass

    def __call__(self, obs, t: int):
        frames = frames_from_obs(obs, self.info["spec"], self.info["normalizer"], self.device)
        return self.wm.imagine_goal(frames)


class RandomGoals:
    """Baseline goal model: the observation of a random step of a random expert episode (seeded)."""

    def __init__(self, pool: list[dict[str, np.ndarray]], seed: int = 0):
        self.pool, self.rng = pool, np.random.default_rng(seed)

    def reset(self, env_seed: int) -> None:
        self.rng = np.random.default_rng(env_seed)

    def __call__(self, obs, t: int):
        return self.pool[int(self.rng.integers(len(self.pool)))]


def idm_action(idm, info, obs, goal, device="cpu") -> np.ndarray:
    """a_t = I(v_t, tau_t, v_g, tau_g) unnormalised; ``goal`` is an env observation dict or a
    dict of model-layout tensors (an imagined goal). Frames the goal lacks (the tactile ones of
    a ``visual_only`` model) are taken from the current observation."""
    spec, norm = info["spec"], info["normalizer"]
    current = frames_from_obs(obs, spec, norm, device)
    if not isinstance(next(iter(goal.values())), torch.Tensor):
        goal = frames_from_obs(goal, spec, norm, device)
    # A camera-only world model imagines no touch: the goal's tactile frames are then the
    # current ones (no change of contact is asked for).
    goal = {**{k: v for k, v in current.items() if k not in goal}, **goal}
    with torch.no_grad():
        chunk = idm(current, goal)[0].cpu().numpy()
    return norm.unnormalize("action", chunk)[0]


def closed_loop(env, env_seed: int, act: Callable[[dict, int], np.ndarray], max_steps: int) -> dict[str, Any]:
    """One episode with ``act(obs, t) -> action``; success as in ``tacbench eval``."""
    obs, info = env.reset(seed=env_seed)
    low, high = env.action_space.low, env.action_space.high
    steps, unstable = 0, False
    for t in range(max_steps):
        obs, _, term, trunc, info = env.step(np.clip(act(obs, t), low, high))
        steps += 1
        unstable = bool(info.get("sim_unstable", False))
        if term or trunc or unstable:
            break
    return {"env_seed": int(env_seed), "success": bool(info["success"]) and not unstable,
            "success_ever": bool(info["success_ever"]), "steps": steps}


def clrs_episodes(env, goals, idm, idm_info, jobs: list[tuple[int, int]], max_steps: int, device="cpu",
                  bar=None) -> list[dict[str, Any]]:
    """Closed-loop rollout success: one episode per job (seed index, episode): at each step the
    goal provider imagines a goal, the IDM decodes a_t, a_t is executed."""
    out = []
    for s, e in jobs:
        seed = eval_env_seed(s, e)
        goals.reset(seed)
        ep = closed_loop(env, seed, lambda obs, t: idm_action(idm, idm_info, obs, goals(obs, t), device), max_steps)
        out.append({"seed_index": s, "episode": e, **ep})
        if bar is not None:
            bar.update(1)
    return out


# --------------------------------------------------------------------------------------------
# Reachability


class ModelPredictor:
    """Final camera frames of M candidate action sequences under the action-conditioned world
    model, (M, H, W, 3) float in [0, 1] at the model's camera resolution."""

    def __init__(self, wm, info, device="cpu"):
        self.wm, self.info, self.device = wm, info, device
        self.size = tuple(info["spec"].obs["rgb"].shape[1:])

    def __call__(self, env, obs, candidates: np.ndarray) -> np.ndarray:
        m = len(candidates)
        frames = frames_from_obs(obs, self.info["spec"], self.info["normalizer"], self.device)
        frames = {k: v.expand(m, *v.shape[1:]) for k, v in frames.items()}
        acts = self.info["normalizer"].normalize("action", candidates.astype(np.float32))
        pred = self.wm.rollout(frames, torch.from_numpy(np.ascontiguousarray(acts, dtype=np.float32)).to(self.device))
        return pred["rgb"][:, -1].permute(0, 2, 3, 1).cpu().numpy()


class SimulatorPredictor:
    """Oracle W_cond: the simulator itself, from the env's saved state (restored afterwards).

    ``twin``: optionally a second env of the same task, sensor and options made with
    ``observe_rgb=False``; the candidates are then simulated there from a copy of the env's
    state and only each final camera frame is rendered (``twin.render()``), which skips the
    camera on the intermediate steps and leaves the controlled env untouched. The frames are
    the same as without a twin."""

    def __init__(self, size: tuple[int, int] | None = None, twin=None):
        self.size, self.twin = size, twin

    def __call__(self, env, obs, candidates: np.ndarray) -> np.ndarray:
        if self.twin is not None:
            return self._on_twin(env, candidates)
        base = env.unwrapped
        state = base.get_state()
        finals = []
        try:
            for seq in candidates:
                last = obs
                for a in seq:
                    last, _, term, trunc, _ = env.step(np.clip(a, env.action_space.low, env.action_space.high))
                    if term or trunc:
                        break
                finals.append(last["rgb"])
                base.set_state(state)
        finally:
            base.set_state(state)
        return _to_unit(np.stack(finals), self.size)

    def _on_twin(self, env, candidates: np.ndarray) -> np.ndarray:
        twin, state = self.twin, env.unwrapped.get_state()
        if twin.unwrapped.world.cfg.camera_size != env.unwrapped.world.cfg.camera_size:
            raise ValueError("the twin env must render at the env's camera size")
        finals = []
        for seq in candidates:
            twin.unwrapped.set_state(state)
            for a in seq:
                _, _, term, trunc, _ = twin.step(np.clip(a, env.action_space.low, env.action_space.high))
                if term or trunc:
                    break
            finals.append(twin.render())
        return _to_unit(np.stack(finals), self.size)


def _to_unit(images: np.ndarray, size: tuple[int, int] | None) -> np.ndarray:
    """uint8 (N, H, W, 3) -> float [0, 1], resized to ``size``."""
    from tacbench.data.dataset import resize_frames

    if size is not None and images.shape[1:3] != tuple(size):
        images = resize_frames(images, tuple(size))
    return images.astype(np.float32) / 255.0


def expert_goal_image(env, env_seed: int) -> np.ndarray | None:
    """v*: the final camera frame of the expert's rollout from ``env_seed`` if it succeeds."""
    frames, success = expert_rollout(env, env_seed)
    return frames[-1]["rgb"] if success else None


def planned_episode(env, env_seed: int, runner, goal_image: np.ndarray | None, predict, candidates: int,
                    horizon: int, max_steps: int) -> dict[str, Any]:
    """One closed-loop episode: sample ``candidates`` sequences from the policy each step, keep
    the one whose predicted final frame is nearest the goal image, execute its first action.
    With ``predict=None`` (S_base) one sequence is sampled and its first action executed."""
    runner.reset()
    target = None if goal_image is None else _to_unit(goal_image[None], predict.size if predict else None)[0]

    def act(obs, t):
        runner.observe(obs)
        if predict is None:
            action = runner.sample_candidates(1)[0, 0]
        else:
            seqs = runner.sample_candidates(candidates)[:, :horizon]
            finals = predict(env, obs, seqs)
            if finals.shape[1:3] != target.shape[:2]:
                finals = _to_unit((finals * 255).astype(np.uint8), target.shape[:2])
            err = ((finals - target[None]) ** 2).mean(axis=(1, 2, 3))
            action = seqs[int(np.argmin(err)), 0]
        runner.executed(action)
        return action

    return closed_loop(env, env_seed, act, max_steps)


def reachability_episodes(env, goal_env, runner, predict, jobs, candidates: int, horizon: int, max_steps: int,
                          bar=None) -> list[dict[str, Any]]:
    """Per job: the goal image from the expert (in ``goal_env``), then the base episode (policy
    alone) and the planned episode (policy + world model), same env seed and policy seed."""
    out = []
    for s, e in jobs:
        seed = eval_env_seed(s, e)
        goal = expert_goal_image(goal_env, seed)
        rec = {"seed_index": s, "episode": e, "env_seed": int(seed), "has_goal": goal is not None}
        if goal is not None:
            base = planned_episode(env, seed, runner, goal, None, candidates, horizon, max_steps)
            opt = planned_episode(env, seed, runner, goal, predict, candidates, horizon, max_steps)
            rec.update(base_success=base["success"], opt_success=opt["success"], base_steps=base["steps"],
                       opt_steps=opt["steps"])
        out.append(rec)
        if bar is not None:
            bar.update(1)
    return out


def gain_stats(episodes: list[dict[str, Any]], seeds: int) -> dict[str, Any]:
    """S_base, S_opt (per-seed stats over the episodes with a goal image) and R = S_opt - S_base."""
    ok = [e for e in episodes if e["has_goal"]]
    base = success_stats([{"seed_index": e["seed_index"], "success": e["base_success"]} for e in ok], seeds)
    opt = success_stats([{"seed_index": e["seed_index"], "success": e["opt_success"]} for e in ok], seeds)
    gains = [o - b for o, b in zip(opt["per_seed"], base["per_seed"])]
    return {"s_base": base, "s_opt": opt, "reachability_gain": float(np.mean(gains)), "gain_per_seed": gains,
            "skipped_no_goal": len(episodes) - len(ok)}


# --------------------------------------------------------------------------------------------
# FVD


def prediction_windows(wm, info, clip_len: int, n_clips: int, device="cpu") -> dict[str, np.ndarray]:
    """Real and imagined windows of ``clip_len`` frames from the held-out episodes: uint8
    (N, T, H, W, C) per frame key, as {"real/<key>": ..., "fake/<key>": ...}."""
    from tacbench.data.dataset import default_collate
    from tacbench.worldmodels.train import dataset, valid_indices

    val = tuple(info["split"]["val"]) or tuple(info["split"]["train"])
    ds = dataset(info["train_cfg"], val, horizon=clip_len - 1)
    index = valid_indices(ds)
    if not index:
        raise ValueError(f"no held-out episode is {clip_len} frames long; use a smaller clip_len")
    picks = [index[int(i)] for i in np.linspace(0, len(index) - 1, min(n_clips, len(index)))]
    keys = wm.frame_keys()
    out: dict[str, list[np.ndarray]] = {}
    for i in range(0, len(picks), 16):
        batch = default_collate([ds[j] for j in picks[i : i + 16]])
        obs = {k: batch["obs"][k].to(device) for k in keys}
        pred = wm.rollout({k: obs[k][:, 0] for k in keys}, batch["action"].to(device))
        for k in keys:
            real = obs[k]
            fake = torch.cat([real[:, :1], pred[k]], 1)
            for tag, x in (("real", real), ("fake", fake)):
                u8 = (x.clamp(0, 1) * 255).round().to(torch.uint8).permute(0, 1, 3, 4, 2).cpu().numpy()
                out.setdefault(f"{tag}/{k}", []).append(u8)
    return {k: np.concatenate(v) for k, v in out.items()}


def _video_frame(windows: dict[str, np.ndarray], i: int, t: int, scale: int = 4) -> np.ndarray:
    """One frame of a prediction video: rows real / imagined, columns camera and tactile."""
    rows = []
    for tag in ("real", "fake"):
        tiles = [windows[k][i, t] for k in windows if k.startswith(tag + "/")]
        h = max(x.shape[0] for x in tiles)
        tiles = [np.repeat(x, 3, axis=-1) if x.shape[-1] == 1 else x[..., :3] for x in tiles]
        tiles = [np.pad(x, ((0, h - x.shape[0]), (0, 2), (0, 0))) for x in tiles]
        rows.append(np.concatenate(tiles, 1))
    img = np.concatenate([rows[0], np.zeros((2, rows[0].shape[1], 3), np.uint8), rows[1]], 0)
    return np.repeat(np.repeat(img, scale, 0), scale, 1)


def write_prediction_videos(windows: dict[str, np.ndarray], folder: Path, n: int, fps: float = 10.0) -> list[str]:
    """mp4 files of real (top) vs imagined (bottom) camera and tactile frames."""
    imageio = require("imageio.v2", "prediction videos")
    require("imageio_ffmpeg", "mp4 prediction videos")
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    first = next(iter(windows.values()))
    for i in range(min(n, len(first))):
        path = folder / f"prediction_{i:02d}.mp4"
        frames = [_video_frame(windows, i, t) for t in range(first.shape[1])]
        imageio.mimwrite(path, frames, fps=fps, macro_block_size=1)
        paths.append(str(path))
    return paths


# --------------------------------------------------------------------------------------------
# The driver


def _store_meta(train_cfg) -> dict[str, Any]:
    from tacbench.data.store import EpisodeStore

    try:
        return dict(EpisodeStore.open(train_cfg.data).meta)
    except (OSError, ValueError, KeyError):
        return {}


def run(cfg: WMEvalConfig) -> dict[str, Any]:
    """Measure the configured metrics; writes and returns the results JSON."""
    from tacbench.worldmodels.train import load_model

    t0 = time.perf_counter()
    wm, info = load_model(cfg.model, device=cfg.device)
    if info["name"] == "idm":
        raise ValueError(f"{cfg.model} is an inverse-dynamics run; pass a world model as model and it as idm")
    meta = _store_meta(info["train_cfg"])
    task, sensor = cfg.task or meta.get("task"), cfg.sensor or meta.get("sensor")
    if not task or not sensor:
        raise ValueError(f"cannot read the task/sensor of {cfg.model}'s data; pass task and sensor")
    env_options = {k: tuple(v) if isinstance(v, list) else v for k, v in meta.get("env_options", [])}
    out = Path(cfg.out) if cfg.out else Path(cfg.model) / f"wm_eval_{task}_{sensor}.json"
    tqdm = require("tqdm", "progress bars").tqdm if cfg.progress else None
    res: dict[str, Any] = {"protocol": PROTOCOL, "model": info["name"], "run": str(cfg.model), "task": task,
                           "sensor": sensor, "checkpoint_step": info["step"], "env_options": sorted(env_options.items()),
                           "metrics": list(cfg.metrics), "fvd": None, "tactile_fd": None, "clrs": None,
                           "reachability_gain": None}
    if "fvd" in cfg.metrics:
        from tacbench.worldmodels.frechet import fvd, tactile_fd

        win = prediction_windows(wm, info, cfg.clip_len, cfg.fvd_clips, cfg.device)
        res["fvd"] = float(fvd(win["real/rgb"], win["fake/rgb"], clip_len=cfg.clip_len, device=cfg.device,
                               progress=cfg.progress))
        tac = [k.split("/", 1)[1] for k in win if k.startswith("real/") and k != "real/rgb"]
        if tac:
            real = np.concatenate([win[f"real/{k}"] for k in tac], axis=3)
            fake = np.concatenate([win[f"fake/{k}"] for k in tac], axis=3)
            res["tactile_fd"] = float(tactile_fd(real, fake))
        res["fvd_clips"], res["clip_len"] = len(win["real/rgb"]), cfg.clip_len
        res["fvd_resolution"] = list(win["real/rgb"].shape[2:4])
        res["prediction_videos"] = write_prediction_videos(win, out.with_name(out.stem + "_videos"), cfg.videos)

    jobs = [(s, e) for s in range(cfg.seeds) for e in range(cfg.episodes)]
    needs_env = [m for m in ("clrs", "reachability") if m in cfg.metrics]
    if needs_env:
        from tacbench.envs import make

        env = make(task, sensor=sensor, **env_options)
        max_steps = cfg.max_steps or int(env.unwrapped.max_episode_steps)
        res.update(episodes_per_seed=cfg.episodes, seeds=cfg.seeds, max_steps=max_steps)
    if "clrs" in cfg.metrics:
        idm, idm_info = load_model(cfg.idm, device=cfg.device)
        if idm_info["name"] != "idm":
            raise ValueError(f"{cfg.idm} is not an inverse-dynamics run (it is {idm_info['name']})")
        bar = tqdm(total=len(jobs), desc=f"CLRS {info['name']} on {task}", unit="ep") if tqdm else None
        eps = clrs_episodes(env, ModelGoals(wm, info, cfg.device), idm, idm_info, jobs, max_steps, cfg.device, bar)
        if bar is not None:
            bar.close()
        res["clrs"] = {**success_stats(eps, cfg.seeds), "episodes": eps, "idm": str(cfg.idm)}
    if "reachability" in cfg.metrics:
        from tacbench.policies.runner import PolicyRunner, RunnerConfig

        horizon = cfg.plan_horizon or info["cfg"].horizon
        goal_env = make(task, sensor=sensor, **env_options)
        eps = []
        bar = tqdm(total=len(jobs), desc=f"R {info['name']} on {task}", unit="ep") if tqdm else None
        for s in range(cfg.seeds):  # the policy's sampling seed is the seed index, as in `tacbench eval`
            runner = PolicyRunner.from_run(cfg.policy, RunnerConfig(n_action_steps=1, seed=s, device=cfg.device))
            eps += reachability_episodes(env, goal_env, runner, ModelPredictor(wm, info, cfg.device),
                                         [j for j in jobs if j[0] == s], cfg.candidates, horizon, max_steps, bar)
        if bar is not None:
            bar.close()
        goal_env.close()
        stats = gain_stats(eps, cfg.seeds)
        res["reachability_gain"] = stats.pop("reachability_gain")
        res["reachability"] = {**stats, "policy": str(cfg.policy), "candidates": cfg.candidates,
                               "plan_horizon": horizon, "episodes": eps}
    if needs_env:
        env.close()
    res["wall_s"] = time.perf_counter() - t0
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(res, indent=2))
    tmp.replace(out)
    res["out"] = str(out)
    return res

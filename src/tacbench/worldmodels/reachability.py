"""The reachability gain R = S_opt - S_base (:mod:`tacbench.worldmodels.protocol`): the policy
proposes M action sequences at every step, a final-frame predictor (the world model,
:class:`ModelPredictor`, or the simulator as oracle, :class:`SimulatorPredictor`) rolls each out,
and the one whose predicted final camera frame is nearest the expert's goal image is executed."""

from __future__ import annotations

from typing import Any

import numpy as np

from tacbench._deps import require
from tacbench._protocol import eval_env_seed, seed_stats
from tacbench.worldmodels.config import GOAL_FRAMES
from tacbench.worldmodels.rollout import closed_loop, expert_rollout_held, frames_from_obs, success_stats

torch = require("torch", "the world-model protocol")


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
        acts = np.ascontiguousarray(self.info["normalizer"].normalize("action", candidates.astype(np.float32)),
                                    dtype=np.float32)
        final = self.wm.final_camera(frames, torch.from_numpy(acts).to(self.device))
        return final.permute(0, 2, 3, 1).cpu().numpy()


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


def expert_goal_image(env, env_seed: int, frame: str = "held_success") -> np.ndarray | None:
    """v*: a camera frame of the expert's successful rollout from ``env_seed`` (None if it fails):
    ``"held_success"`` (default) the frame at which success has held for the hold time, with the
    object still in the hand where the task ends that way; ``"final"`` the rollout's last frame,
    after the expert has let go and retreated (docs/worldmodels.md says why that is the worse
    target); ``"progress"`` the frames up to held success, (N, H, W, 3), for
    :class:`ProgressGoal`."""
    if frame not in GOAL_FRAMES:
        raise ValueError(f"goal frame must be one of {GOAL_FRAMES}, got {frame!r}")
    frames, success, held = expert_rollout_held(env, env_seed)
    if not success or held is None:
        return None
    if frame == "progress":
        return np.stack([f["rgb"] for f in frames[:held + 1]])
    return frames[held if frame == "held_success" else -1]["rgb"]


class ProgressGoal:
    """A goal that moves along the expert's path (``goal_frame="progress"``; not the paper's
    protocol, which ranks by the distance to one goal image): at every step, the expert's frame
    ``horizon`` steps past the frame of its path nearest (MSE) the current camera frame, capped at
    its frame at held success. The match only moves forward, at most ``window`` frames a step
    (default 2 x horizon), so a slip does not pull the sub-goal back.

    Why: a greedy H-step planner scoring candidates by their distance to the held-success frame
    can prefer not to approach, since along the expert's own successful path on the doors that
    distance rises during the reach and grasp and falls only during the pull; with the
    simulator as predictor it lowered the pulling door's success from 60% to 7%
    (docs/worldmodels.md, RESULTS.md session g)."""

    def __init__(self, frames: np.ndarray, horizon: int, window: int | None = None):
        if frames.ndim != 4 or len(frames) < 1:
            raise ValueError(f"expected the expert's frames (N, H, W, 3), got shape {frames.shape}")
        self.frames, self.horizon = frames, int(horizon)
        self.window = int(window) if window is not None else 2 * self.horizon
        self.index = 0

    def __call__(self, current: np.ndarray) -> np.ndarray:
        """The sub-goal for the current frame (same size and scale as ``frames``)."""
        hi = min(len(self.frames), self.index + self.window + 1)
        err = ((self.frames[self.index:hi] - current[None]) ** 2).mean(axis=(1, 2, 3))
        self.index += int(np.argmin(err))
        return self.frames[min(self.index + self.horizon, len(self.frames) - 1)]


def planned_episode(env, env_seed: int, runner, goal_image: np.ndarray | None, predict, candidates: int,
                    horizon: int, max_steps: int) -> dict[str, Any]:
    """One closed-loop episode: sample ``candidates`` sequences from the policy each step, keep
    the one whose predicted final frame is nearest the goal image, execute its first action.
    A goal of several frames, (N, H, W, 3), is the expert's path for a :class:`ProgressGoal`.
    With ``predict=None`` (S_base) one sequence is sampled and its first action executed."""
    runner.reset()
    size = predict.size if predict else None
    target = path = None
    if goal_image is not None and goal_image.ndim == 4:
        path = ProgressGoal(_to_unit(goal_image, size), horizon)
    elif goal_image is not None:
        target = _to_unit(goal_image[None], size)[0]

    def act(obs, t):
        nonlocal target
        runner.observe(obs)
        if predict is None:
            action = runner.sample_candidates(1)[0, 0]
        else:
            if path is not None:
                target = path(_to_unit(obs["rgb"][None], path.frames.shape[1:3])[0])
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
                          bar=None, goal_frame: str = "held_success") -> list[dict[str, Any]]:
    """Per job: the goal image from the expert (in ``goal_env``), then the base episode (policy
    alone) and the planned episode (policy + world model), same env seed and policy seed."""
    out = []
    for s, e in jobs:
        seed = eval_env_seed(s, e)
        goal = expert_goal_image(goal_env, seed, goal_frame)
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
    """S_base, S_opt (per-seed stats over the episodes with a goal image) and R = S_opt - S_base
    (its mean, and ``gain``: mean, std and 95% t-interval over the per-seed differences)."""
    ok = [e for e in episodes if e["has_goal"]]
    base = success_stats([{"seed_index": e["seed_index"], "success": e["base_success"]} for e in ok], seeds)
    opt = success_stats([{"seed_index": e["seed_index"], "success": e["opt_success"]} for e in ok], seeds)
    gains = [o - b for o, b in zip(opt["per_seed"], base["per_seed"])]
    return {"s_base": base, "s_opt": opt, "reachability_gain": float(np.mean(gains)), "gain_per_seed": gains,
            "gain": seed_stats(gains, bounds=(-1.0, 1.0)),
            "skipped_no_goal": len(episodes) - len(ok)}


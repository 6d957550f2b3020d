"""The closed loops of the world-model protocol (:mod:`tacbench.worldmodels.protocol`): env
observations as model inputs, the expert's rollout, one episode under any controller, and the
success statistics over seeds. Shared by CLRS (:mod:`.clrs`) and the reachability gain
(:mod:`.reachability`)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from tacbench._deps import require
from tacbench._protocol import seed_stats

torch = require("torch", "the world-model protocol")


def frames_from_obs(obs: Mapping[str, np.ndarray], spec, normalizer, device="cpu") -> dict[str, Any]:
    """An env observation as a batch of one, in the layout the model's dataset served."""
    from tacbench.policies.runner import frame_to_tensor

    return {k: torch.from_numpy(frame_to_tensor(spec, normalizer, k, obs[k]))[None].to(device) for k in spec.obs}


def success_stats(episodes: list[dict[str, Any]], seeds: int) -> dict[str, Any]:
    """Mean, std and 95% t-interval over seeds of the per-seed success rates (as ``tacbench eval``)."""
    rates = [float(np.mean([e["success"] for e in episodes if e["seed_index"] == s] or [0.0])) for s in range(seeds)]
    return seed_stats(rates)

def expert_rollout(env, env_seed: int) -> tuple[list[dict[str, np.ndarray]], bool]:
    """The expert's observations from ``env_seed`` (reset frame first) and its success."""
    frames, success, _ = expert_rollout_held(env, env_seed)
    return frames, success


def expert_rollout_held(env, env_seed: int) -> tuple[list[dict[str, np.ndarray]], bool, int | None]:
    """:func:`expert_rollout` plus the index into the frames of the first observation at which
    success has held for the task's hold time (None if it never does)."""
    obs, info = env.reset(seed=env_seed)
    frames, held = [obs], None
    for _ in range(env.unwrapped.max_episode_steps):
        obs, _, term, trunc, info = env.step(env.unwrapped.expert_action())
        frames.append(obs)
        if held is None and info["success"]:
            held = len(frames) - 1
        if term or trunc:
            break
    return frames, bool(info["success"]), held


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


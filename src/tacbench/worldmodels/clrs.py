"""CLRS, closed-loop rollout success (:mod:`tacbench.worldmodels.protocol`): at every control
step a goal provider imagines a goal, the inverse-dynamics model decodes the action, the action
is executed in the simulator. Goal providers: the world model (:class:`ModelGoals`) and, as
oracle and baseline for the tests, :class:`ExpertGoals` and :class:`RandomGoals`."""

from __future__ import annotations

from typing import Any

import numpy as np

from tacbench._deps import require
from tacbench._protocol import eval_env_seed
from tacbench.worldmodels.rollout import closed_loop, expert_rollout, frames_from_obs

torch = require("torch", "the world-model protocol")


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


"""Helpers shared by the task tests: expert rollouts and the reward's rank correlation with time."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tacbench.sim.transforms import quat_yaw, wrap_angle


@dataclass
class Rollout:
    """One episode. ``infos`` and ``rewards``: one per step; ``phases`` and ``records``: after
    the reset, then after every step; ``deepest``: the deepest interpenetration [m] seen at a
    control step, of (rigid-rigid contacts, contacts with the compliant finger pads)."""

    infos: list[dict[str, Any]] = field(default_factory=list)
    rewards: np.ndarray = field(default_factory=lambda: np.zeros(0))
    deepest: list[float] = field(default_factory=lambda: [0.0, 0.0])
    phases: list[str] = field(default_factory=list)
    records: list[Any] = field(default_factory=list)

    @property
    def info(self) -> dict[str, Any]:
        """The last step's info ({} before any step)."""
        return self.infos[-1] if self.infos else {}


def run_expert(env, seed: int, steps: int | None = None, until_success: bool = False,
               act: Callable | None = None, record: Callable | None = None) -> Rollout:
    """Reset ``env`` with ``seed`` and step ``act(env)`` (default: the expert) for at most
    ``steps`` (default: the episode length), stopping at termination, truncation, an unstable
    simulation or, with ``until_success``, the first step whose info reports success.
    ``record(env)`` is kept after the reset and after every step. Asserts the state finite."""
    env.reset(seed=seed)
    world = env.world
    pads = np.array([world.model.geom(g).id for g in world.names.pad_geoms])
    out = Rollout()
    rewards = []

    def note():
        out.phases.append(env.task.expert_phase)
        if record is not None:
            out.records.append(record(env))

    note()
    for _ in range(steps or env.max_episode_steps):
        _, r, term, trunc, info = env.step(env.expert_action() if act is None else act(env))
        rewards.append(r)
        out.infos.append(info)
        d = world.data
        assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
        c = d.contact
        on_pad = np.isin(c.geom1, pads) | np.isin(c.geom2, pads)
        for k, sel in enumerate((~on_pad, on_pad)):
            if sel.any():
                out.deepest[k] = max(out.deepest[k], float(-c.dist[sel].min()))
        note()
        if term or trunc or info["sim_unstable"] or (until_success and info["success"]):
            break
    out.rewards = np.array(rewards)
    return out


def spearman_with_time(x) -> float:
    """Spearman rank correlation of the sequence ``x`` with its step index (ties broken by
    order)."""
    ranks = np.argsort(np.argsort(x, kind="stable"), kind="stable")
    return float(np.corrcoef(ranks, np.arange(len(x)))[0, 1])


def nut_yaw(env) -> float:
    """The screw_nut_bolt nut's yaw [rad], a ``record`` for :func:`nut_turns`."""
    return quat_yaw(env.task.privileged_state(env.world)["nut_quat"])


def nut_turns(run: Rollout) -> float:
    """How far [turns, clockwise positive] the screw_nut_bolt nut turned from the moment it
    seated on the thread (the expert going on from descend to turn); ``run`` recorded
    :func:`nut_yaw`."""
    turned, seated = 0.0, False
    for k in range(len(run.infos)):
        if seated:
            turned -= wrap_angle(run.records[k + 1] - run.records[k])
        seated = seated or (run.phases[k] == "descend" and run.phases[k + 1] == "turn")
    return turned / (2 * np.pi)


def hold_delay(env, seed: int = 0) -> int | None:
    """Control steps from the first step whose success predicate holds (``success_now``) to the
    step where the success counts (held for 0.5 s) along the expert's episode; None if never."""
    env.reset(seed=seed)
    first_now = None
    for t in range(env.max_episode_steps):
        _, _, _, _, info = env.step(env.expert_action())
        if info["success_now"] and first_now is None:
            first_now = t
        if info["success"]:
            return None if first_now is None else t - first_now
    return None


def assert_socket_and_inhand_in_ranges(task, truth: dict, inhand: dict) -> None:
    """The insertion family's socket pose and in-hand draws lie in the documented ranges."""
    pos, quat = truth["socket_pos"], truth["socket_quat"]
    assert task.SOCKET_X[0] <= pos[0] <= task.SOCKET_X[1] and task.SOCKET_Y[0] <= pos[1] <= task.SOCKET_Y[1]
    assert task.SOCKET_YAW[0] - 1e-9 <= quat_yaw(quat) <= task.SOCKET_YAW[1] + 1e-9
    assert task.INHAND_TILT[0] <= inhand["tilt"] <= task.INHAND_TILT[1]
    assert task.INHAND_X[0] <= inhand["x"] <= task.INHAND_X[1]

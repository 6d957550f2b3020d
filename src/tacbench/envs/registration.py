"""`tacbench.make`, Gymnasium registration (``TacBench/<CamelName>-v0``) and vector envs."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from tacbench.envs.env import TacBenchEnv, make_config
from tacbench.tasks import camel_name, get_task, list_tasks


def make(task: str, sensor: str = "none", render_mode: str | None = "rgb_array", **kwargs: Any) -> TacBenchEnv:
    """Create the environment for ``task`` with ``sensor`` on both pads.

    Keyword arguments are :class:`~tacbench.envs.env.EnvConfig` or
    :class:`~tacbench.sim.SimConfig` fields, e.g. ``make("stack_cube", control_hz=10)``.
    """
    get_task(task)  # validate the name first, with the list of valid names
    return TacBenchEnv(task, make_config(sensor, **kwargs), render_mode=render_mode)


def gym_id(task: str) -> str:
    return f"TacBench/{camel_name(task)}-v0"


def register_all() -> None:
    """Register every task with Gymnasium (idempotent)."""
    for name in list_tasks():
        env_id = gym_id(name)
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="tacbench.envs.registration:make", kwargs={"task": name})


def make_vec(
    task: str, num_envs: int, sensor: str = "none", vectorization: str = "sync", **kwargs: Any
) -> gym.vector.VectorEnv:
    """``num_envs`` copies of the env in a Gymnasium vector env (``"sync"`` or ``"async"``:
    one worker process per copy). Each copy gets its own seed: ``reset(seed=s)`` seeds copy i
    with ``s + i``."""
    if num_envs < 1:
        raise ValueError(f"num_envs must be at least 1, got {num_envs}")
    make_config(sensor, **kwargs)  # fail early on bad options, in this process
    get_task(task)
    fns = [lambda: make(task, sensor=sensor, **kwargs) for _ in range(num_envs)]
    if vectorization == "sync":
        return gym.vector.SyncVectorEnv(fns)
    if vectorization == "async":
        return gym.vector.AsyncVectorEnv(fns, context="spawn")
    raise ValueError(f"vectorization must be 'sync' or 'async', got {vectorization!r}")

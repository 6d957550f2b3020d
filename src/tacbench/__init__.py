"""Tac-Bench: visuotactile robot learning benchmark on MuJoCo.

>>> import tacbench
>>> env = tacbench.make("stack_cube", sensor="none")
>>> obs, info = env.reset(seed=0)

Importing the package (or a low layer of it, such as ``tacbench.sim``) imports no task: the
names below load on first use, and the Gymnasium ids ``TacBench/<CamelName>-v0`` are registered
from the task files' names, so ``gymnasium.make`` imports the one task it makes.
"""

__version__ = "0.1.0"

import importlib
import importlib.util
import pkgutil
from typing import Any

_LAZY = {"EnvConfig": "tacbench.envs", "make": "tacbench.envs", "make_vec": "tacbench.envs",
         "register_all": "tacbench.envs", "list_sensors": "tacbench.sensors", "list_tasks": "tacbench.tasks"}

__all__ = ["__version__", *sorted(_LAZY)]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'tacbench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


def _register_gym_ids() -> None:
    """Register ``TacBench/<CamelName>-v0`` for every task module ``tacbench/tasks/<name>.py``
    (a task registers itself under its module's name; ``tests/test_package.py`` checks it) without
    importing the task: what :func:`tacbench.envs.register_all` does from the task registry."""
    import gymnasium as gym

    for info in pkgutil.iter_modules(importlib.util.find_spec("tacbench.tasks").submodule_search_locations):
        if info.name.startswith("_") or info.name in ("base", "registry"):
            continue
        env_id = "TacBench/" + "".join(part.capitalize() for part in info.name.split("_")) + "-v0"
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="tacbench.envs.registration:make", kwargs={"task": info.name})


_register_gym_ids()

"""Task registry: a decorator registers a task class under its ``name``."""

from __future__ import annotations

import importlib
import pkgutil

from tacbench.sim import PLATFORMS
from tacbench.tasks.base import Task

_TASKS: dict[str, type[Task]] = {}
_discovered = False


def register_task(cls: type[Task]) -> type[Task]:
    """Class decorator: add ``cls`` to the registry under ``cls.name``."""
    if not cls.name or cls.name != cls.name.lower() or " " in cls.name:
        raise ValueError(f"task class {cls.__name__} needs a snake_case `name`, got {cls.name!r}")
    if cls.name in _TASKS and _TASKS[cls.name] is not cls:
        raise ValueError(f"task name {cls.name!r} is registered twice ({_TASKS[cls.name].__name__}, {cls.__name__})")
    _TASKS[cls.name] = cls
    return cls


def _discover() -> None:
    """Import every module of this package once, so that adding a task file is enough."""
    global _discovered
    if _discovered:
        return
    import tacbench.tasks as pkg

    for info in pkgutil.iter_modules(pkg.__path__):
        if not info.name.startswith("_") and info.name not in ("base", "registry"):
            importlib.import_module(f"tacbench.tasks.{info.name}")
    _discovered = True


def list_tasks(rl_tuned: bool | None = None, platform: str | None = None) -> list[str]:
    """Names of the registered tasks, sorted: all of them (default), or with ``rl_tuned=True``
    only those whose dense reward is shaped for reinforcement learning (``Task.rl_tuned``; see
    :class:`~tacbench.tasks.base.Task` for how they were chosen), with ``rl_tuned=False`` only the
    others; ``platform`` keeps only the tasks of that robot platform (``"panda"``: the paper's
    14 tasks; ``"aloha"``)."""
    _discover()
    if rl_tuned is not None and not isinstance(rl_tuned, bool):
        raise ValueError(f"rl_tuned must be True, False or None, got {rl_tuned!r}")
    if platform is not None:
        if platform not in PLATFORMS:
            raise ValueError(f"unknown robot platform {platform!r}; valid: {sorted(PLATFORMS)}")
    return sorted(name for name, cls in _TASKS.items()
                  if (rl_tuned is None or cls.rl_tuned is rl_tuned) and (platform is None or cls.platform == platform))


def get_task(name: str) -> type[Task]:
    """The task class registered as ``name``; unknown names raise ValueError listing the valid ones."""
    _discover()
    try:
        return _TASKS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(sorted(_TASKS))}") from None


def require_platform(task: str, platform: str, what: str, registered_only: bool = False) -> None:
    """Raise ValueError unless ``task`` runs on ``platform``: for the layers built for one
    robot's action and observation layout (``what`` names the feature). ``registered_only``:
    a name that is not a registered task passes (a dataset written by other code, e.g. a
    synthetic one in tests, names no platform); otherwise it raises as :func:`get_task`."""
    _discover()
    if registered_only and task not in _TASKS:
        return
    actual = get_task(task).platform
    if actual != platform:
        raise ValueError(f"{what} supports the {platform!r} platform's tasks only; task {task!r} runs on "
                         f"{actual!r} (a {get_task(task).__name__} has its own action and observation layout)")


def camel_name(name: str) -> str:
    """``stack_cube`` -> ``StackCube``."""
    return "".join(part.capitalize() for part in name.split("_"))

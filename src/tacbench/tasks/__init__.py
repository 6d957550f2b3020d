"""Tasks: one file per task; each registers itself with ``@register_task``."""

from tacbench.tasks.base import Task
from tacbench.tasks.registry import camel_name, get_task, list_tasks, register_task, require_platform

__all__ = ["Task", "camel_name", "get_task", "list_tasks", "register_task", "require_platform"]

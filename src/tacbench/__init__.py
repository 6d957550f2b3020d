"""Tac-Bench: visuotactile robot learning benchmark on MuJoCo.

>>> import tacbench
>>> env = tacbench.make("stack_cube", sensor="none")
>>> obs, info = env.reset(seed=0)
"""

__version__ = "0.1.0"

from tacbench.envs import EnvConfig, make, make_vec, register_all
from tacbench.sensors import list_sensors
from tacbench.tasks import list_tasks

register_all()

__all__ = ["EnvConfig", "__version__", "list_sensors", "list_tasks", "make", "make_vec", "register_all"]

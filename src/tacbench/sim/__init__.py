"""MuJoCo world: Panda arm and gripper, impedance controller, cameras, stepping, state."""

from tacbench.sim.controller import ControllerConfig
from tacbench.sim.panda import PandaConfig, RobotNames
from tacbench.sim.world import SimConfig, World, new_scene

__all__ = ["ControllerConfig", "PandaConfig", "RobotNames", "SimConfig", "World", "new_scene"]

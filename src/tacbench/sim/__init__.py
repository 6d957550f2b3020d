"""MuJoCo world: robot platforms (the Panda, ALOHA), their controllers, cameras, stepping, state."""

from tacbench.sim.aloha import AlohaConfig, AlohaWorld
from tacbench.sim.controller import ControllerConfig
from tacbench.sim.panda import PandaConfig, RobotNames
from tacbench.sim.world import PLATFORMS, SimConfig, World, WorldBase, get_platform, make_world, new_scene

__all__ = ["PLATFORMS", "AlohaConfig", "AlohaWorld", "ControllerConfig", "PandaConfig", "RobotNames", "SimConfig",
           "World", "WorldBase", "get_platform", "make_world", "new_scene"]

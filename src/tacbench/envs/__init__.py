"""Gymnasium environments assembling sim + sensors + task."""

from tacbench.envs.env import EnvConfig, TacBenchEnv, make_config
from tacbench.envs.registration import gym_id, make, make_vec, register_all

__all__ = ["EnvConfig", "TacBenchEnv", "gym_id", "make", "make_config", "make_vec", "register_all"]

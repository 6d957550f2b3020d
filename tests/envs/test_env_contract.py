"""Contract tests over every registered task (and sensor): a new task is tested automatically."""

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import tacbench
from tacbench.envs import gym_id

TASKS = tacbench.list_tasks()
SENSORS = tacbench.list_sensors()  # the three sensors and "none": every test below covers 15 x 4

# The 14 tasks of the paper (shared/TASKS.md).
PAPER_TASKS = ("stack_cube", "peg_insertion", "usb_insertion", "plug_insertion", "screw_nut_bolt", "gears_assembly",
               "bulb_assembly", "ball_classification", "object_search", "blind_insertion", "test_tube_arrangement",
               "sliding_door_open", "pulling_door_open", "hinge_door_open")


def test_the_suite_is_the_14_tasks_of_the_paper():
    assert sorted(tacbench.list_tasks(platform="panda")) == sorted(PAPER_TASKS)
    assert set(TASKS) - set(PAPER_TASKS) == set(tacbench.list_tasks(platform="aloha")) == {"bimanual_handover"}
    with pytest.raises(ValueError, match="platform"):
        tacbench.list_tasks(platform="ur5")
    assert {"gelsight_r15", "gelsight_mini", "flexitac"} <= set(SENSORS)
    spec = Path(__file__).resolve().parents[2].parent / "shared" / "TASKS.md"  # beside a checkout
    if spec.exists():
        names = re.findall(r"^\| `([a-z_]+)` \|", spec.read_text(), flags=re.M)
        assert sorted(names) == sorted(PAPER_TASKS)


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("sensor", SENSORS)
def test_check_env(task, sensor):
    env = tacbench.make(task, sensor=sensor)
    check_env(env, skip_render_check=False)
    env.close()


@pytest.mark.parametrize("task", TASKS)
@pytest.mark.parametrize("sensor", SENSORS)
def test_runs_and_observations_match_space(task, sensor):
    env = tacbench.make(task, sensor=sensor)
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert info["success"] is False
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs)
        assert np.isfinite(reward)
        for key in ("success", "success_now", "success_ever", "sim_unstable"):
            assert isinstance(info[key], bool)
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_gym_registration(task):
    env = gym.make(gym_id(task), observe_rgb=False)
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"proprio"}
    env.close()


@pytest.mark.parametrize("task", TASKS)
def test_seeded_resets_identical(task):
    a, b = tacbench.make(task), tacbench.make(task)
    oa, _ = a.reset(seed=11)
    ob, _ = b.reset(seed=11)
    oc, _ = a.reset(seed=12)
    for key in oa:
        np.testing.assert_array_equal(oa[key], ob[key])
    assert not np.array_equal(oa["rgb"], oc["rgb"])
    actions = np.random.default_rng(0).uniform(-1, 1, size=(5, *a.action_space.shape))
    a.reset(seed=11)
    for act in actions:
        ra = a.step(act)
        rb = b.step(act)
        np.testing.assert_array_equal(ra[0]["proprio"], rb[0]["proprio"])
        assert ra[1] == rb[1]


@pytest.mark.parametrize("task", TASKS)
def test_state_round_trip(task):
    env = tacbench.make(task, observe_rgb=False)
    env.reset(seed=5)
    for _ in range(15):
        env.step(env.expert_action())
    state = env.get_state()
    rollout = []
    for _ in range(10):
        obs, r, *_ = env.step(env.expert_action())
        rollout.append((obs["proprio"].copy(), r))
    env.reset(seed=99)  # go somewhere else entirely, then come back
    env.set_state(state)
    for proprio, r in rollout:
        obs, r2, *_ = env.step(env.expert_action())
        np.testing.assert_array_equal(obs["proprio"], proprio)
        assert r2 == r


@pytest.mark.parametrize("task", TASKS)
def test_expert_action_in_action_space(task):
    env = tacbench.make(task, observe_rgb=False)
    env.reset(seed=0)
    for _ in range(5):
        a = env.expert_action()
        assert env.action_space.contains(a)
        env.step(a)

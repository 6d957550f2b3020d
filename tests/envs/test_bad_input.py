import numpy as np
import pytest

import tacbench


@pytest.fixture(scope="module")
def env():
    e = tacbench.make("stack_cube", observe_rgb=False)
    e.reset(seed=0)
    yield e
    e.close()


def test_unknown_task_lists_valid_names():
    with pytest.raises(ValueError, match="stack_cube"):
        tacbench.make("no_such_task")


def test_unknown_sensor_lists_valid_names():
    with pytest.raises(ValueError, match="unknown sensor.*gelsight_mini"):
        tacbench.make("stack_cube", sensor="no_such_sensor")


def test_unknown_option_lists_valid_options():
    with pytest.raises(ValueError, match="control_hz"):
        tacbench.make("stack_cube", not_an_option=1)


def test_bad_config_values():
    with pytest.raises(ValueError, match="substeps"):
        tacbench.make("stack_cube", control_hz=33.0)
    with pytest.raises(ValueError, match="camera_size"):
        tacbench.make("stack_cube", camera_size=(0, 10))


@pytest.mark.parametrize("action", [np.zeros(6), np.zeros((1, 7)), np.array([np.nan, 0, 0, 0, 0, 0, 0]),
                                    np.array([0, 0, np.inf, 0, 0, 0, 0])])
def test_bad_actions_raise_without_stepping(env, action):
    before = env.get_state()
    with pytest.raises(ValueError):
        env.step(action)
    np.testing.assert_array_equal(env.get_state()["physics"], before["physics"])
    assert env.get_state()["elapsed"] == before["elapsed"]


def test_out_of_range_actions_are_clipped():
    a, b = (tacbench.make("stack_cube", observe_rgb=False) for _ in range(2))
    a.reset(seed=1)
    b.reset(seed=1)
    big = np.array([5.0, -7.0, 3.0, 2.0, -9.0, 4.0, 10.0])
    oa = a.step(big)[0]
    ob = b.step(np.clip(big, -1, 1))[0]
    np.testing.assert_array_equal(oa["proprio"], ob["proprio"])


def test_unstable_simulation_is_reported_not_crashed():
    env = tacbench.make("stack_cube", observe_rgb=False)
    env.reset(seed=0)
    # Corrupt the state: a huge velocity makes MuJoCo's integrator diverge.
    env.world.data.qvel[:] = 1e12
    obs, reward, terminated, truncated, info = env.step(np.zeros(7))
    assert info["sim_unstable"] is True
    assert truncated is True
    assert all(np.all(np.isfinite(v)) for v in obs.values())


def test_instability_is_sticky_and_never_a_success():
    env = tacbench.make("stack_cube", observe_rgb=False)
    env.reset(seed=0)
    env._held = 100  # as if success had been holding
    env.world.data.qvel[:] = 1e12
    _, _, _, truncated, info = env.step(np.zeros(7))
    assert info["sim_unstable"] and truncated and not info["success"]
    _, _, _, truncated, info = env.step(np.zeros(7))  # MuJoCo reset the state; still over
    assert info["sim_unstable"] and truncated
    env.reset(seed=0)
    assert not env.step(np.zeros(7))[4]["sim_unstable"]


def test_expert_action_is_idempotent_within_a_step():
    a, b = (tacbench.make("stack_cube", observe_rgb=False) for _ in range(2))
    a.reset(seed=3)
    b.reset(seed=3)
    for _ in range(60):
        act = a.expert_action()
        for _ in range(3):
            np.testing.assert_array_equal(a.expert_action(), act)
        np.testing.assert_array_equal(b.expert_action(), act)
        a.step(act)
        b.step(act)


def test_unknown_reset_options_raise():
    e = tacbench.make("stack_cube", observe_rgb=False)
    try:
        with pytest.raises(ValueError, match="reset\\(\\) takes no options.*foo"):
            e.reset(seed=0, options={"foo": 1})
        obs, _ = e.reset(seed=0, options={})  # empty options are no options
        assert "proprio" in obs
    finally:
        e.close()


def test_a_closed_env_refuses_to_run():
    import gymnasium as gym

    e = tacbench.make("stack_cube", observe_rgb=False)
    e.reset(seed=0)
    state = e.unwrapped.get_state()
    e.close()
    e.close()  # closing twice is fine
    for call in (lambda: e.step(np.zeros(7)), lambda: e.reset(seed=0), lambda: e.unwrapped.get_state(),
                 lambda: e.unwrapped.set_state(state), lambda: e.unwrapped.expert_action()):
        with pytest.raises(gym.error.ClosedEnvironmentError, match="closed"):
            call()


def test_camera_size_is_bounded():
    from tacbench.sim.world import MAX_CAMERA_SIDE

    with pytest.raises(ValueError, match=f"at most {MAX_CAMERA_SIDE}"):
        tacbench.make("stack_cube", camera_size=(5000, 5000))

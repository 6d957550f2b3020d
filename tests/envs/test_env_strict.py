"""The env contract's strict edges: no episode before reset, real numeric actions only, an
all-or-nothing set_state, and the Gymnasium success key."""

import gymnasium as gym
import numpy as np
import pytest
from envutil import same_state

import tacbench


@pytest.fixture(scope="module")
def env():
    e = tacbench.make("stack_cube", sensor="flexitac", render_mode=None, observe_rgb=False)
    yield e
    e.close()


def test_calls_before_reset_raise_reset_needed():
    e = tacbench.make("peg_insertion", render_mode=None, observe_rgb=False)
    for call in (lambda: e.step(np.zeros(7, np.float32)), e.expert_action, e.get_state):
        with pytest.raises(gym.error.ResetNeeded, match=r"before calling env.reset\(\)"):
            call()
    e.reset(seed=0)
    e.step(np.zeros(7, np.float32))
    e.close()


@pytest.mark.parametrize("bad", [np.zeros(7, complex), np.array(["0"] * 7), np.array([None] * 7, dtype=object),
                                 [0j] * 7])
def test_only_real_numeric_actions(env, bad):
    env.reset(seed=0)
    before = env.get_state()["elapsed"]
    with pytest.raises(ValueError, match="real numeric"):
        env.step(bad)
    assert env.get_state()["elapsed"] == before  # nothing stepped
    env.step(np.zeros(7, np.int64))  # integers are real numbers




@pytest.mark.parametrize("entry", ["rng", "task", "touch", "elapsed"])
def test_a_failed_set_state_leaves_the_env_as_it_was(env, entry):
    env.reset(seed=1)
    for _ in range(5):
        env.step(env.expert_action())
    good = env.get_state()
    env.reset(seed=2)
    for _ in range(3):
        env.step(env.expert_action())
    current = env.get_state()
    bad = dict(good)
    bad[entry] = {"garbage": object()} if entry != "elapsed" else "not a number"
    with pytest.raises(Exception):  # noqa: B017 - any rejection, as long as nothing changed
        env.set_state(bad)
    assert same_state(env.get_state(), current)
    with pytest.raises(ValueError, match="lacks entries"):
        env.set_state({"physics": good["physics"]})
    assert same_state(env.get_state(), current)


@pytest.mark.parametrize("task", tacbench.list_tasks())
def test_set_state_starts_a_fresh_env_exactly(task):
    """A never-reset env (a planner's twin) takes a snapshot and continues as the original does;
    a rejected snapshot leaves it needing a reset."""
    src = tacbench.make(task, sensor="flexitac", render_mode=None, observe_rgb=False)
    src.reset(seed=4)
    for _ in range(3):
        src.step(src.expert_action())
    state = src.get_state()
    twin = tacbench.make(task, sensor="flexitac", render_mode=None, observe_rgb=False)
    with pytest.raises(ValueError, match="lacks entries"):
        twin.set_state({"physics": state["physics"]})
    with pytest.raises(Exception):  # noqa: B017 - any rejection
        twin.set_state({**state, "elapsed": "not a number"})
    with pytest.raises(gym.error.ResetNeeded):
        twin.get_state()
    twin.set_state(state)
    assert same_state(twin.get_state(), state)
    a = src.expert_action()
    np.testing.assert_array_equal(twin.expert_action(), a)
    ours, theirs = src.step(a)[0], twin.step(a)[0]
    for k, v in ours.items():
        np.testing.assert_array_equal(theirs[k], v, err_msg=f"{task}: {k}")
    src.close()
    twin.close()


def test_is_success_mirrors_success(env):
    _, info = env.reset(seed=0)
    assert info["is_success"] is info["success"] is False
    for _ in range(env.max_episode_steps):
        _, _, term, trunc, info = env.step(env.expert_action())
        assert info["is_success"] == info["success"]
        if info["success"] or term or trunc:
            break
    assert info["is_success"] is True


@pytest.mark.parametrize("kw, match", [
    (dict(observe_rgb="no"), "observe_rgb must be True or False"),
    (dict(obs_state=1), "obs_state must be True or False"),
    (dict(max_episode_steps=0), "max_episode_steps must be >= 1"),
    (dict(max_episode_steps=-1), "max_episode_steps must be >= 1"),
    (dict(max_episode_steps=10.0), "max_episode_steps must be an integer"),
    (dict(impratio=-1.0), "impratio must be > 0"),
    (dict(noslip_iterations=-2), "noslip_iterations must be >= 0"),
    (dict(control_hz=float("nan")), "control_hz must be finite"),
    (dict(timestep="0.002"), "timestep must be a real number"),
    (dict(camera_size=(64.5, 64)), r"camera_size\[0\] must be an integer"),
    (dict(camera_size=(64,)), r"camera_size must be \(height, width\)"),
    (dict(camera_size=(0, 64)), r"camera_size\[0\] must be >= 1"),
])
def test_bad_config_fields_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        tacbench.make("stack_cube", render_mode=None, **kw)


def test_good_config_values_of_other_types_are_accepted():
    e = tacbench.make("stack_cube", render_mode=None, observe_rgb=np.bool_(False), max_episode_steps=np.int64(7),
                      camera_size=[32, 48])
    assert e.max_episode_steps == 7 and e.cfg.sim.camera_size == (32, 48)
    e.close()


def test_pad_penetration_is_reported_and_overpress_flagged(env):
    _, info = env.reset(seed=0)
    assert info["pad_penetration_mm"] == [0.0, 0.0] and info["gel_overpress"] is False
    peak = 0.0
    for _ in range(60):
        _, _, _, _, info = env.step(env.expert_action())
        peak = max(peak, *info["pad_penetration_mm"])
        assert info["gel_overpress"] is (max(info["pad_penetration_mm"]) > env.sensor.gel_thickness_mm)
    assert 0.0 < peak < env.sensor.gel_thickness_mm  # the grasp indents the film, within its thickness
    env.touch.penetration_m = np.array([0.0, 1.5 * env.sensor.gel_thickness_m])
    assert env.touch.gel_events()["gel_overpress"] is True


@pytest.mark.parametrize("sensor", ["flexitac", "gelsight_mini"])
def test_every_output_reads_the_depth_clamped_at_the_gel_thickness(sensor):
    """An object driven past the gel (a soft-contact wedge) is flagged, and no tactile output
    sees an indentation deeper than the gel is thick."""
    import dataclasses

    e = tacbench.make("stack_cube", sensor=sensor, tactile_mode="depth", render_mode=None, observe_rgb=False)
    e.reset(seed=0)
    thick = e.sensor.gel_thickness_m
    read = e.touch._reader.read

    def too_deep(model, data):
        r = read(model, data)
        depth = r.depth.copy()
        depth[1, 3, 4] = 2.0 * thick
        return dataclasses.replace(r, depth=depth)

    e.touch._reader.read = too_deep
    obs, _, _, _, info = e.step(np.zeros(7, np.float32))
    assert info["gel_overpress"] is True and max(info["pad_penetration_mm"]) == pytest.approx(2e3 * thick)
    assert obs["tactile_right"].max() == pytest.approx(thick) and obs["tactile_right"][3, 4] == pytest.approx(thick)
    assert e.tactile_raw()["depth"][1, 3, 4] == pytest.approx(2.0 * thick)  # the raw overlap is kept
    e.close()


def test_no_touch_reports_zero_penetration():
    e = tacbench.make("stack_cube", render_mode=None, observe_rgb=False)
    _, info = e.reset(seed=0)
    _, _, _, _, info = e.step(np.zeros(7, np.float32))
    assert info["pad_penetration_mm"] == [0.0, 0.0] and info["gel_overpress"] is False
    e.close()

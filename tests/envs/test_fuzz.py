"""Property-based fuzz of the env's inputs (actions, make options, set_state) and a bounded
random-action stress run over every task: bad input is a clear ValueError/TypeError (or
ResetNeeded), never a crash, a NaN or a half-applied change."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from envutil import same_state  # noqa: E402
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402

import tacbench  # noqa: E402

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
                derandomize=True)


@pytest.fixture(scope="module")
def env():
    e = tacbench.make("peg_insertion", sensor="flexitac", render_mode=None, observe_rgb=False)
    e.reset(seed=0)
    yield e
    e.close()


def _finite(obs) -> bool:
    return all(np.all(np.isfinite(np.asarray(v, np.float64))) for v in obs.values())


_dtypes = st.sampled_from([np.float32, np.float64, np.int64, np.int8, np.bool_, np.complex64, np.uint8])
_actions = st.one_of(
    hnp.arrays(_dtypes, st.sampled_from([(7,), (6,), (8,), (1, 7), (), (7, 1)]),
               elements=st.integers(0, 1)),
    hnp.arrays(np.float64, (7,), elements=st.floats(allow_nan=True, allow_infinity=True)),
    st.lists(st.one_of(st.floats(), st.integers(-10, 10), st.text(max_size=2), st.none()), min_size=0, max_size=9),
)


@FUZZ
@given(action=_actions)
def test_any_action_steps_finitely_or_is_refused(env, action):
    before = env.get_state()["elapsed"]
    try:
        obs, reward, term, trunc, info = env.step(action)
    except (ValueError, TypeError):
        assert env.get_state()["elapsed"] == before  # refused without stepping
        return
    assert _finite(obs) and np.isfinite(reward) and not info["sim_unstable"]


_values = st.one_of(st.none(), st.booleans(), st.integers(-5, 500), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=4), st.tuples(st.integers(-2, 300), st.integers(-2, 300)),
                    st.tuples(st.floats(0, 300), st.integers(1, 300)), st.lists(st.integers(0, 3), max_size=3))
_fields = st.sampled_from(["observe_rgb", "max_episode_steps", "terminate_on_success", "obs_state", "timestep",
                           "control_hz", "impratio", "noslip_iterations", "camera_size", "sensor"])


@FUZZ
@given(field=_fields, value=_values)
def test_any_make_option_builds_a_working_env_or_is_refused_by_name(field, value):
    kw = {field: value}
    sensor = kw.pop("sensor", "none")
    try:
        e = tacbench.make("stack_cube", sensor=sensor, render_mode=None, **{"observe_rgb": False, **kw})
    except (ValueError, TypeError, KeyError) as err:
        assert field in str(err) or "sensor" in str(err) or "substeps" in str(err), err
        return
    try:
        obs, _ = e.reset(seed=0)
        obs, *_ = e.step(np.zeros(7, np.float32))
        assert _finite(obs)
    finally:
        e.close()




_junk = st.one_of(st.none(), st.integers(-3, 3), st.floats(allow_nan=True), st.text(max_size=3),
                  st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
                  hnp.arrays(np.float64, st.integers(0, 4), elements=st.floats(-1, 1)))


@FUZZ
@given(entry=st.sampled_from(["physics", "task", "touch", "elapsed", "held", "success_ever", "unstable", "rng"]),
       junk=_junk)
def test_a_rejected_set_state_changes_nothing(env, entry, junk):
    good = env.get_state()
    env.step(env.expert_action())
    current = env.get_state()
    bad = {**good, entry: junk}
    try:
        env.set_state(bad)
    except Exception:  # noqa: BLE001 - any rejection is fine, provided nothing changed
        assert same_state(env.get_state(), current)
    else:
        env.set_state(current)  # accepted (a coercible value): put the episode back
    obs, *_ = env.step(np.zeros(7, np.float32))
    assert _finite(obs)


@pytest.mark.parametrize("task", tacbench.list_tasks())
def test_random_actions_stress_every_task(task):
    """40 uniformly random actions from 3 seeds with FlexiTac (every sensor: -m slow): no
    instability, no non-finite value; gel overpress events are counted in info."""
    _stress(task, "flexitac", seeds=3, steps=40)


@pytest.mark.slow
@pytest.mark.parametrize("sensor", ["none", "gelsight", "gelsight_mini"])
@pytest.mark.parametrize("task", tacbench.list_tasks())
def test_random_actions_stress_every_task_and_sensor(task, sensor):
    _stress(task, sensor, seeds=2, steps=60)


def _stress(task, sensor, seeds, steps):
    e = tacbench.make(task, sensor=sensor, render_mode=None, observe_rgb=False)
    rng = np.random.default_rng(0)
    overpress = 0
    for seed in range(seeds):
        obs, info = e.reset(seed=seed)
        for _ in range(steps):
            obs, reward, term, trunc, info = e.step(rng.uniform(-1, 1, e.action_space.shape).astype(np.float32))
            assert not info["sim_unstable"], (task, sensor, seed)
            assert _finite(obs) and np.isfinite(reward), (task, sensor, seed)
            overpress += info["gel_overpress"]
            if term or trunc:
                break
    e.close()
    with pytest.raises(gym.error.ResetNeeded):
        tacbench.make(task, sensor=sensor, render_mode=None, observe_rgb=False).step(np.zeros(e.action_space.shape))
    print(f"{task}/{sensor}: {overpress} gel overpress steps")

"""Touch in the env: pads mounted per sensor, images respond to contact, state round-trips."""

import dataclasses

import numpy as np
import pytest

import tacbench
from tacbench import sensors

TOUCH_SENSORS = [s for s in tacbench.list_sensors() if sensors.get_sensor(s).has_touch]


@pytest.fixture(scope="module")
def quiet_mini():
    """A noise-free GelSight Mini registered under its own name."""
    spec = dataclasses.replace(sensors.get_sensor("gelsight_mini"), name="gelsight_mini_quiet", noise_std=0.0)
    sensors.register_sensor(spec, overwrite=True)
    yield spec
    sensors.SENSORS.pop(spec.name)  # leave the registry as it was


def test_no_contact_gives_the_reference_image(quiet_mini):
    env = tacbench.make("stack_cube", sensor=quiet_mini.name, observe_rgb=False)
    obs, _ = env.reset(seed=0)  # gripper open, high above the cubes
    ref = sensors.reference_image(quiet_mini)
    np.testing.assert_array_equal(obs["tactile_left"], ref)
    np.testing.assert_array_equal(obs["tactile_right"], ref)
    assert env.tactile_raw()["depth"].max() == 0.0


@pytest.mark.parametrize("sensor", TOUCH_SENSORS)
def test_grasp_shows_in_both_pads(sensor):
    env = tacbench.make("peg_insertion", sensor=sensor, observe_rgb=False)
    env.reset(seed=1)  # the peg is held from the start
    raw = env.tactile_raw()
    assert raw["depth"].shape[0] == 2 and (raw["depth"].reshape(2, -1).max(axis=1) > 1e-4).all()
    # the gripper's force limit is what the pads feel
    np.testing.assert_allclose(raw["normal_force"], env.world.cfg.robot.grip_force, rtol=0.1)
    env_free = tacbench.make("stack_cube", sensor=sensor, observe_rgb=False)
    free, _ = env_free.reset(seed=1)
    held, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))  # keep the gripper closed
    spec = sensors.get_sensor(sensor)
    change = np.abs(held["tactile_left"].astype(float) - free["tactile_left"].astype(float))
    # the contact patch stands out of the sensor noise (std noise_std per pixel / taxel)
    assert np.percentile(change, 99) > 8 * spec.noise_std


def test_pads_follow_the_sensor_size():
    for name in TOUCH_SENSORS:
        env = tacbench.make("stack_cube", sensor=name, observe_rgb=False)
        spec = sensors.get_sensor(name)
        gel = env.world.model.geom(env.world.names.pad_geoms[0])
        np.testing.assert_allclose(2 * gel.size[:2], spec.footprint_size_m, atol=1e-9)


def test_sensor_changes_only_the_tactile_observations():
    spaces = {s: tacbench.make("stack_cube", sensor=s, observe_rgb=True).observation_space
              for s in tacbench.list_sensors()}
    base = spaces["none"]
    for name, space in spaces.items():
        tactile = {k for k in space.spaces if k.startswith("tactile_")}
        assert tactile == (set() if name == "none" else {"tactile_left", "tactile_right"})
        for key, sub in base.spaces.items():
            assert space[key] == sub
    # The reset distribution does not depend on the sensor either.
    poses = []
    for name in tacbench.list_sensors():
        env = tacbench.make("stack_cube", sensor=name, observe_rgb=False)
        env.reset(seed=4)
        poses.append(env.world.data.xpos[[env.task._pick_body, env.task._base_body]].copy())
    for p in poses[1:]:
        np.testing.assert_array_equal(p, poses[0])


@pytest.mark.parametrize("sensor", ["gelsight_mini", "flexitac"])
def test_touch_state_round_trip(sensor):
    env = tacbench.make("peg_insertion", sensor=sensor, observe_rgb=False)
    env.reset(seed=2)
    for _ in range(12):
        env.step(env.expert_action())
    state = env.get_state()
    ref = [env.step(env.expert_action())[0] for _ in range(4)]
    env.reset(seed=3)
    env.set_state(state)
    for r in ref:
        obs = env.step(env.expert_action())[0]
        for key in r:
            np.testing.assert_array_equal(obs[key], r[key])


def test_tactile_raw_empty_without_touch():
    env = tacbench.make("stack_cube", observe_rgb=False)
    env.reset(seed=0)
    assert env.tactile_raw() == {}


@pytest.mark.parametrize("task", ["usb_insertion", "plug_insertion", "peg_insertion"])
def test_tactile_depth_matches_contact_penetration(task):
    """Boxes read too deep in MuJoCo's SDF depth near their edges; the reader clips each pad's
    map to the deepest contact, so the peak indentation equals MuJoCo's penetration."""
    env = tacbench.make(task, sensor="flexitac", observe_rgb=False)
    env.reset(seed=101)
    env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))
    d = env.world.data
    pads = {env.world.model.geom(g).id for g in env.world.names.pad_geoms}
    pen = [max([-d.contact.dist[i] for i in range(d.ncon) if {d.contact.geom1[i], d.contact.geom2[i]} & {p}] or [0])
           for p in [env.world.model.geom(g).id for g in env.world.names.pad_geoms]]
    raw = env.tactile_raw()
    assert len(pads) == 2 and min(pen) > 1e-4
    np.testing.assert_allclose(raw["depth"].reshape(2, -1).max(axis=1), pen, rtol=0.05)


def test_flexitac_raw_counts_exposed():
    env = tacbench.make("peg_insertion", sensor="flexitac", observe_rgb=False)
    obs, _ = env.reset(seed=0)
    counts = env.tactile_raw()["counts"]
    assert counts.dtype == np.uint8 and counts.shape == (2, 16, 16)
    np.testing.assert_array_equal(counts[0], np.rint(obs["tactile_left"] * 255).astype(np.uint8))

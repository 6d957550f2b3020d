"""The finger drive: speed-limited closing and opening, the squeeze, the setpoint anti-windup."""

import mujoco
import numpy as np
import pytest

from tacbench.sim import SimConfig, World, new_scene
from tacbench.sim.gripper import FINGER_TRAVEL

CLOSE, OPEN = [0, 0, 0, 0, 0, 0, 1.0], [0, 0, 0, 0, 0, 0, -1.0]
HALF = 0.015  # half width of the fixed block between the pads [m]


def _world(block: bool) -> World:
    cfg = SimConfig()
    spec, names = new_scene(cfg)
    if block:  # a rigid block fixed between the pads at the home posture
        probe = World(*new_scene(cfg), cfg)
        probe.reset_robot()
        tcp = probe.ee_pose()[0]
        spec.worldbody.add_geom(name="block", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.01, HALF, 0.01], pos=tcp)
    w = World(spec, names, cfg)
    w.reset_robot()
    return w


def _step(world: World, action) -> None:
    world.apply_action(np.asarray(action, dtype=float))
    assert world.step()


def _pad_penetration(world: World) -> float:
    """Deepest overlap [m] of any contact involving a pad."""
    pads = {world.model.geom(g).id for g in world.names.pad_geoms}
    d = world.data
    return max([-d.contact[i].dist for i in range(d.ncon) if {d.contact[i].geom1, d.contact[i].geom2} & pads] + [0.0])


def test_fingers_move_at_the_configured_speed():
    world = _world(block=False)
    v, hz = world.cfg.robot.finger_speed, world.cfg.control_hz
    widths = [world.gripper_width()]
    for _ in range(20):
        _step(world, CLOSE)
        widths.append(world.gripper_width())
    per_step = -np.diff(widths)
    # Two fingers at v each: the width shrinks by 2 v / hz per step until they meet.
    np.testing.assert_allclose(per_step[1:14], 2 * v / hz, rtol=0.05)
    n_close = int(np.argmax(np.asarray(widths) < 1e-4))
    assert n_close == pytest.approx(FINGER_TRAVEL / v * hz, abs=2)
    assert world.gripper_settled()
    _step(world, OPEN)
    assert not world.gripper_settled()  # moving
    for _ in range(20):
        _step(world, OPEN)
    assert world.gripper_width() > 2 * FINGER_TRAVEL - 1e-3
    assert world.gripper_settled()


def test_squeeze_reaches_grip_force_without_overshoot():
    world = _world(block=True)
    worst, speeds = 0.0, []
    for _ in range(12):
        world.apply_action(np.asarray(CLOSE, dtype=float))
        for _ in range(world.cfg.substeps):  # watch every physics substep, not only the step ends
            assert world.step(1)
            worst = max(worst, _pad_penetration(world))
            speeds.append(np.abs(world.data.qvel[world.finger_dof]).max())
    settled = _pad_penetration(world)
    assert world.gripper_settled()
    force = np.abs(world.data.actuator_force[world.gripper_ids])
    np.testing.assert_allclose(force, world.cfg.robot.grip_force, rtol=0.02)
    assert world.gripper_width() == pytest.approx(2 * HALF, abs=2e-3)
    assert max(speeds) < 1.1 * world.cfg.robot.finger_speed
    # The unlimited position servo this drive replaced hit this block at 2.7 m/s and overlapped it
    # by 13 mm inside a step (0.14 mm settled); at 50 mm/s the transient adds 0.4 mm.
    assert worst < 1e-3
    assert settled < 3e-4


def test_opening_starts_at_once_after_a_long_squeeze():
    world = _world(block=True)
    for _ in range(30):
        _step(world, CLOSE)
    w0 = world.gripper_width()
    _step(world, OPEN)
    # Without anti-windup the setpoint would sit at 0 and need 0.3 s to come back to the block.
    assert world.gripper_width() - w0 > 1e-3


def test_state_round_trip_includes_the_finger_setpoints():
    world = _world(block=False)
    for _ in range(4):
        _step(world, CLOSE)
    state = world.get_state()
    runs = []
    for _ in range(2):
        world.set_state(state)
        widths = []
        for _ in range(5):
            _step(world, CLOSE)
            widths.append(world.gripper_width())
        runs.append(widths)
    assert runs[0] == runs[1]


def test_finger_speed_is_validated():
    from tacbench.sim.panda import PandaConfig

    with pytest.raises(ValueError, match="finger_speed"):
        PandaConfig(finger_speed=0.0)

"""Mount a tactile sensor on both finger pads and turn contact into observations.

This is where the robot (``sim``) meets the sensor models (``sensors``): the pad bodies of the
gripper receive one :func:`tacbench.sensors.add_tactile_pad` each, whose gel box replaces the
robot's plain pad collider, with the robot's pad friction and the sensor's own softness.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import mujoco
import numpy as np

from tacbench import sensors
from tacbench.sim import PandaConfig, RobotNames

SIDES = ("left", "right")


def robot_config_for(sensor: sensors.SensorSpec, robot: PandaConfig) -> PandaConfig:
    """The robot's pads sized to the sensor's gel footprint (no plain collider when it has touch)."""
    if not sensor.has_touch:
        return robot
    return dataclasses.replace(
        robot, pad_size=sensor.footprint_size_m, pad_thickness=sensor.gel_thickness_m, pad_collider=False
    )


class Touch:
    """The tactile pipeline of one env: pads, reader, shear state, rendering.

    Per observation: one :class:`~tacbench.sensors.TouchReader` read (contact depth on the pad
    meshes and the total normal force per pad), a shear update, and the sensor's renderer.
    """

    def __init__(self, sensor: sensors.SensorSpec):
        self.sensor = sensor
        self.handles: list[sensors.PadHandle] = []
        self._reader: sensors.TouchReader | None = None
        self._shear = sensors.ShearTracker(sensor, len(SIDES)) if sensor.has_touch else None
        self._last: dict[str, np.ndarray] | None = None
        self.penetration_m = np.zeros(len(SIDES))  # per pad, at the last observation [m]

    @property
    def active(self) -> bool:
        return self.sensor.has_touch

    def mount(self, spec: mujoco.MjSpec, names: RobotNames, robot: PandaConfig) -> RobotNames:
        """Add a pad to each finger; returns the robot names with the gel geoms as pad geoms."""
        if not self.active:
            return names
        geoms = []
        for side, body in zip(SIDES, names.pad_bodies):
            handle = sensors.add_tactile_pad(spec, spec.body(body), self.sensor, f"tactile_{side}")
            gel = spec.geom(handle.geom)
            gel.friction = list(robot.pad_friction)
            gel.solref = list(self.sensor.gel_solref)  # the sensor's own softness (gel vs film)
            gel.solimp = list(robot.pad_solimp)
            gel.condim = 4
            gel.priority = 1
            gel.mass = 0.002
            self.handles.append(handle)
            geoms.append(handle.geom)
        return dataclasses.replace(names, pad_geoms=(geoms[0], geoms[1]))

    def bind(self, model: mujoco.MjModel) -> None:
        if self.active:
            self._reader = sensors.TouchReader(model, self.handles)

    def reset(self) -> None:
        if self._shear is not None:
            self._shear.reset()
        self._last = None
        self.penetration_m = np.zeros(len(SIDES))

    def gel_events(self) -> dict[str, Any]:
        """``pad_penetration_mm`` (left, right): the deepest indentation of each pad at the last
        observation, before the renderer's ``max_depth_mm`` clip; ``gel_overpress``: True when
        a pad was indented deeper than its gel (or film) is thick, i.e. the object was driven
        through the elastomer into the finger behind it (the simulation does not stop it;
        the rendered image saturates). Zeros and False without touch."""
        pen = getattr(self, "penetration_m", np.zeros(len(SIDES)))
        return {"pad_penetration_mm": [float(1e3 * p) for p in pen],
                "gel_overpress": bool(self.active and float(pen.max()) > self.sensor.gel_thickness_m)}

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``tactile_left`` / ``tactile_right`` observations at the current state."""
        if not self.active:
            return {}
        reading = self._reader.read(model, data)
        shear = self._shear.update(reading)
        self._last = {"depth": reading.depth, "shear": shear, "normal_force": reading.normal_force}
        self.penetration_m = reading.depth.reshape(len(SIDES), -1).max(axis=1)
        if self.sensor.kind == "pressure":
            images, self._last["counts"] = sensors.render_pressure(self.sensor, reading.depth, rng,
                                                                   reading.normal_force)
        else:
            images = sensors.render_tactile(self.sensor, reading.depth, shear, rng, reading.normal_force)
        return {f"tactile_{side}": images[i] for i, side in enumerate(SIDES)}

    def raw(self) -> dict[str, np.ndarray]:
        """Raw signals of the last observation: ``depth`` (2, H, W) [m], ``shear`` (2, H, W, 2) [m]
        in each pad's frame, ``normal_force`` (2,) [N], and for pressure sensors ``counts``
        (2, rows, cols) uint8 raw readings; left pad first. Empty without touch, and after
        ``set_state`` until the next observation."""
        return {} if self._last is None else {k: v.copy() for k, v in self._last.items()}

    def spaces(self) -> dict[str, Any]:
        import gymnasium as gym

        if not self.active:
            return {}
        shape = sensors.observation_space_shape(self.sensor)
        dtype = sensors.observation_dtype(self.sensor)
        high = 255 if dtype == np.uint8 else 1.0
        return {f"tactile_{side}": gym.spaces.Box(0, high, shape, dtype) for side in SIDES}

    def get_state(self) -> dict[str, Any]:
        return {} if self._shear is None else self._shear.get_state()

    def set_state(self, state: dict[str, Any]) -> None:
        if self._shear is not None:
            self._shear.set_state(state)
        self._last = None
        self.penetration_m = np.zeros(len(SIDES))

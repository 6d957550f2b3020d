"""Mount a tactile sensor on every finger pad and turn contact into observations.

This is where the robot (``sim``) meets the sensor models (``sensors``): the pad bodies of the
robot's grippers (two on the Panda, four on ALOHA) receive one
:func:`tacbench.sensors.add_tactile_pad` each, whose gel box replaces the robot's plain pad
collider, with the robot's pad friction and the sensor's own softness. Each pad's observation
key is ``tactile_<label>``, the label from the robot's names (``pad_labels``: ``left`` and
``right`` on the Panda).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import mujoco
import numpy as np

from tacbench import sensors
from tacbench.sensors import outputs


def robot_config_for(sensor: sensors.SensorSpec, robot):
    """The robot's pads sized to the sensor's gel footprint (no plain collider when it has touch)."""
    if not sensor.has_touch:
        return robot
    return dataclasses.replace(
        robot, pad_size=sensor.footprint_size_m, pad_thickness=sensor.gel_thickness_m, pad_collider=False
    )


class Touch:
    """The tactile pipeline of one env: pads, reader, shear state, rendering.

    Per observation: one :class:`~tacbench.sensors.TouchReader` read (contact depth on the pad
    meshes and the total normal force per pad), a shear update, and the output of ``mode``
    (:data:`tacbench.sensors.outputs.MODES`; ``image`` is the sensor's renderer).
    ``marker_dropout`` and ``marker_noise_px`` apply to ``marker_flow``
    (:func:`tacbench.sensors.outputs.marker_flow`). ``randomize`` (optical sensors): each
    episode draws one :class:`~tacbench.sensors.OpticalVariation` per pad (lighting gain,
    marker-grid offset and rotation, noise level; :class:`~tacbench.sensors.VariationRanges`)
    from the env's generator, after the task's reset draws.
    """

    def __init__(self, sensor: sensors.SensorSpec, mode: str = "image", marker_dropout: float = 0.0,
                 marker_noise_px: float = 0.0, randomize: bool = False):
        outputs.check_mode(sensor, mode)
        if (marker_dropout or marker_noise_px) and mode != "marker_flow":
            raise ValueError("marker_dropout and marker_noise_px apply to tactile_mode 'marker_flow' only")
        if randomize and sensor.kind != "optical":
            raise ValueError(f"tactile_randomize applies to optical sensors (GelSight), not {sensor.name!r}")
        self.sensor = sensor
        self.mode = mode
        self.marker_dropout = marker_dropout
        self.marker_noise_px = marker_noise_px
        self.randomize = randomize
        self.variation: list[sensors.OpticalVariation] | None = None
        self.handles: list[sensors.PadHandle] = []
        self._reader: sensors.TouchReader | None = None
        self.labels: tuple[str, ...] = ("left", "right")  # the pads, set by mount()
        self._shear: sensors.ShearTracker | None = None  # made by mount() for a sensor with touch
        self._last: dict[str, np.ndarray] | None = None
        self.penetration_m = np.zeros(len(self.labels))  # per pad, at the last observation [m]

    @property
    def active(self) -> bool:
        return self.sensor.has_touch

    def mount(self, spec: mujoco.MjSpec, names, robot):
        """Add a pad to each finger (``names.pad_bodies``, labelled by ``names.pad_labels``);
        returns the robot names with the gel geoms as pad geoms."""
        self.labels = tuple(names.pad_labels)
        if len(self.labels) != len(names.pad_bodies):
            raise ValueError(f"robot names give {len(names.pad_bodies)} pads but {len(self.labels)} labels")
        self.penetration_m = np.zeros(len(self.labels))
        if not self.active:
            return names
        self._shear = sensors.ShearTracker(self.sensor, len(self.labels))
        geoms = []
        for side, body in zip(self.labels, names.pad_bodies):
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
        return names.with_pad_geoms(tuple(geoms))

    def bind(self, model: mujoco.MjModel) -> None:
        if self.active:
            self._reader = sensors.TouchReader(model, self.handles)

    def reset(self, rng: np.random.Generator | None = None) -> None:
        """Forget contact; with ``randomize``, draw this episode's variation from ``rng``."""
        if self._shear is not None:
            self._shear.reset()
        self._last = None
        self.penetration_m = np.zeros(len(self.labels))
        if self.randomize:
            if rng is None:
                raise ValueError("a randomized sensor needs the episode's rng at reset")
            self.variation = [sensors.sample_variation(self.sensor, rng) for _ in self.labels]

    def gel_events(self) -> dict[str, Any]:
        """``pad_penetration_mm`` (one per pad, in ``labels`` order): the deepest indentation of each pad at the last
        observation, before the renderer's ``max_depth_mm`` clip; ``gel_overpress``: True when
        a pad was indented deeper than its gel (or film) is thick, i.e. the object was driven
        through the elastomer into the finger behind it (the simulation does not always stop it:
        its contacts are soft). Every tactile output then reads the depth clamped at the gel's
        thickness. Zeros and False without touch."""
        pen = getattr(self, "penetration_m", np.zeros(len(self.labels)))
        return {"pad_penetration_mm": [float(1e3 * p) for p in pen],
                "gel_overpress": bool(self.active and float(pen.max()) > self.sensor.gel_thickness_m)}

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """The ``tactile_<label>`` observation of every pad at the current state."""
        if not self.active:
            return {}
        reading = self._reader.read(model, data)
        shear = self._shear.update(reading)
        self._last = {"depth": reading.depth, "shear": shear, "normal_force": reading.normal_force,
                      "tangential_force": reading.tangential_force}
        self.penetration_m = reading.depth.reshape(len(self.labels), -1).max(axis=1)
        # A gel cannot be indented deeper than it is thick (it sits on the rigid finger): every
        # output sees the depth clamped there; gel_events() flags the steps that needed it.
        depth = np.minimum(reading.depth, self.sensor.gel_thickness_m)
        if self.sensor.kind == "pressure":  # the raw counts are kept in every mode
            images, self._last["counts"] = sensors.render_pressure(self.sensor, depth, rng,
                                                                   reading.normal_force)
        if self.mode == "image":
            if self.sensor.kind == "optical":
                images = sensors.render_optical(self.sensor, depth, shear, rng, variation=self.variation)
        elif self.mode == "depth":
            images = depth.astype(np.float32)
        elif self.mode == "force_field":
            images = outputs.force_field(self.sensor, depth, shear, reading.normal_force,
                                         reading.tangential_force)
        elif self.mode == "summary":
            images = outputs.contact_summary(self.sensor, depth, shear, reading.normal_force,
                                             reading.tangential_force)
        else:
            images = outputs.marker_flow(self.sensor, depth, shear, rng, self.marker_dropout,
                                         self.marker_noise_px, self.variation)
        return {f"tactile_{side}": images[i] for i, side in enumerate(self.labels)}

    def reference(self) -> dict[str, np.ndarray]:
        """The no-contact observation of each pad in this mode, noise off: the optical reference
        image (background and markers at rest; subtract it for difference images, as real
        GelSight pipelines do), the FlexiTac no-load map (its baseline), zeros otherwise."""
        if not self.active:
            return {}
        if self.mode == "image":
            zero = np.zeros((len(self.labels), *self.sensor.depth_shape))
            if self.sensor.kind == "optical":
                ref = sensors.render_optical(self.sensor, zero, None, None, variation=self.variation)
            else:
                ref = sensors.render_tactile(self.sensor, zero, None, None, np.zeros(len(self.labels)))
        else:
            ref = np.zeros((len(self.labels), *outputs.output_shape(self.sensor, self.mode)), np.float32)
            if self.mode == "marker_flow":
                ref[..., 2] = 1.0
        return {f"tactile_{side}": ref[i] for i, side in enumerate(self.labels)}

    def raw(self) -> dict[str, np.ndarray]:
        """Raw signals of the last observation, one row per pad (P = 2 on the Panda, 4 on ALOHA):
        ``depth`` (P, H, W) [m], ``shear`` (P, H, W, 2) [m]
        in each pad's frame, ``normal_force`` (P,) [N], ``tangential_force`` (P, 2) [N] (the
        friction force on each pad, pad frame), and for pressure sensors ``counts``
        (P, rows, cols) uint8 raw readings; in ``labels`` order (left pad first). Empty without touch, and after
        ``set_state`` until the next observation."""
        return {} if self._last is None else {k: v.copy() for k, v in self._last.items()}

    def spaces(self) -> dict[str, Any]:
        import gymnasium as gym

        if not self.active:
            return {}
        shape = outputs.output_shape(self.sensor, self.mode)
        if self.mode == "image":
            dtype = sensors.observation_dtype(self.sensor)
            box = gym.spaces.Box(0, 255 if dtype == np.uint8 else 1.0, shape, dtype)
        elif self.mode == "depth":
            box = gym.spaces.Box(0.0, np.inf, shape, np.float32)
        elif self.mode == "marker_flow":
            low = np.full(shape, -np.inf, np.float32)
            high = np.full(shape, np.inf, np.float32)
            low[..., 2], high[..., 2] = 0.0, 1.0
            box = gym.spaces.Box(low, high, shape, np.float32)
        else:  # force_field, summary: signed channels (normal force and area are >= 0)
            box = gym.spaces.Box(-np.inf, np.inf, shape, np.float32)
        return {f"tactile_{side}": box for side in self.labels}

    def get_state(self) -> dict[str, Any]:
        state = {} if self._shear is None else self._shear.get_state()
        if self.randomize:
            state["variation"] = list(self.variation) if self.variation is not None else None
        return state

    def set_state(self, state: dict[str, Any]) -> None:
        if self._shear is not None:
            self._shear.set_state(state)
        if self.randomize:
            if "variation" not in state:
                raise ValueError("touch state lacks the episode's sensor variation (tactile_randomize)")
            self.variation = None if state["variation"] is None else list(state["variation"])
        self._last = None
        self.penetration_m = np.zeros(len(self.labels))

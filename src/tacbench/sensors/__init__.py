"""Tactile sensors: contact geometry (depth, shear) -> optical image or pressure map.

Typical use by the layers above (one model, two finger pads)::

    from tacbench import sensors

    spec = sensors.get_sensor("gelsight_mini")
    left = sensors.add_tactile_pad(mjspec, left_tip, spec, "left", pos, quat)    # build time
    right = sensors.add_tactile_pad(mjspec, right_tip, spec, "right", pos, quat)
    model = mjspec.compile()
    reader = sensors.TouchReader(model, [left, right])
    shear = sensors.ShearTracker(spec, n_pads=2)
    ...
    touch = reader.read(model, data)            # once per observation, not per substep
    s = shear.update(touch)                     # (2, h, w, 2) m; state: get_state/set_state
    obs = sensors.render_tactile(spec, touch.depth, s, rng, touch.normal_force)
    # obs[0] -> tactile_left, obs[1] -> tactile_right; raw: touch.depth, s

Frames and what MuJoCo's tactile sensor measures: :mod:`tacbench.sensors.contact`.
"""

from __future__ import annotations

import numpy as np

from .contact import PadHandle, TouchReader, TouchReading, add_tactile_pad, enable_mesh_touch, pad_grid, touch_warnings
from .optical import marker_positions, reference_image, render_optical
from .pressure import pressure_to_force, render_pressure
from .shear import ShearTracker
from .spec import SENSORS, SensorSpec, get_sensor, list_sensors, register_sensor
from .variation import OpticalVariation, VariationRanges, sample_variation

__all__ = [
    "SENSORS", "SensorSpec", "get_sensor", "list_sensors", "register_sensor",
    "PadHandle", "TouchReader", "TouchReading", "add_tactile_pad", "enable_mesh_touch", "pad_grid",
    "touch_warnings", "ShearTracker", "render_optical", "reference_image", "render_pressure",
    "OpticalVariation", "VariationRanges", "sample_variation", "marker_positions",
    "pressure_to_force", "render_tactile", "observation_space_shape", "observation_dtype",
]


def observation_space_shape(sensor: SensorSpec) -> tuple[int, ...]:
    """Shape of one pad's observation: (240, 320, 3) optical, (16, 16) FlexiTac, (0,) none."""
    return (0,) if sensor.kind == "none" else tuple(sensor.image_shape)


def observation_dtype(sensor: SensorSpec) -> np.dtype:
    """uint8 for optical sensors, float32 (normalised [0, 1]) for pressure and none."""
    return np.dtype(np.uint8) if sensor.kind == "optical" else np.dtype(np.float32)


def render_tactile(sensor: SensorSpec, depth: np.ndarray, shear: np.ndarray | None,
                   rng: np.random.Generator | None, normal_force: np.ndarray | None = None) -> np.ndarray:
    """Observation arrays for N pads: (N, *observation_space_shape(sensor)).

    depth: (N, h, w) m at ``sensor.depth_shape``; shear: (N, h, w, 2) m or None (used by
    optical sensors); rng: noise source or None for no noise; normal_force: (N,) N or None (used
    by pressure sensors, see :mod:`tacbench.sensors.pressure`). For ``none`` pass any depth with
    N rows (or an int N) and get (N, 0) float32.
    """
    if sensor.kind == "none":
        n = depth if isinstance(depth, (int, np.integer)) else len(depth)
        return np.zeros((n, 0), np.float32)
    if sensor.kind == "optical":
        return render_optical(sensor, depth, shear, rng)
    return render_pressure(sensor, depth, rng, normal_force)[0]

"""A standalone probe scene: one tactile pad and a probe pressed into it, rendered to a PNG strip.

The pad lies at the world origin with its normal (+z) up; the probe hangs above it on three
slide joints (world x, y, z = pad x, y, z), so it can be placed kinematically (exact depth) or
pushed with a force by a motor on z. Gravity is off. Probes (dimensions in mm):

* ``sphere``: radius 6;
* ``edge``: a box 8 x 16 x 8 rotated 45 degrees about y, pressing a straight edge along pad y;
* ``cylinder``: radius 4, length 16, lying along pad y (line contact);
* ``peg``: radius 3, upright, pressing its flat end.

This backs the ``tacbench tactile`` command (see :func:`render_probe_strip`).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .contact import PadHandle, TouchReader, TouchReading, add_tactile_pad
from .optical import render_optical
from .pressure import render_pressure
from .shear import ShearTracker
from .spec import SensorSpec, get_sensor

PROBES = ("sphere", "edge", "cylinder", "peg")


@dataclass
class ProbeScene:
    """Compiled probe scene. ``bottom``: height of the probe's lowest point above its body
    origin is ``-bottom`` (m), so the probe touches the pad when its z coordinate is ``bottom``."""

    sensor: SensorSpec
    probe: str
    model: mujoco.MjModel
    data: mujoco.MjData
    pad: PadHandle
    reader: TouchReader
    bottom: float

    def place(self, depth_m: float, x_m: float = 0.0, y_m: float = 0.0) -> TouchReading:
        """Put the probe ``depth_m`` into the gel at lateral offset (x, y), at rest; read touch."""
        self.data.qpos[:] = [x_m, y_m, self.bottom - depth_m]
        self.data.qvel[:] = 0.0
        return self.reader.read(self.model, self.data)

    def push(self, force_n: float, seconds: float = 1.0) -> TouchReading:
        """Push the probe down with ``force_n`` newtons (motor on z) until it settles; read."""
        self.data.qpos[:] = [0.0, 0.0, self.bottom]
        self.data.qvel[:] = 0.0
        self.data.ctrl[:] = -force_n
        for _ in range(int(round(seconds / self.model.opt.timestep))):
            mujoco.mj_step(self.model, self.data)
        return self.reader.read(self.model, self.data)


def build_probe_scene(sensor: SensorSpec | str, probe: str = "sphere") -> ProbeScene:
    """The pad of ``sensor`` and the ``probe`` (one of :data:`PROBES`)."""
    sensor = get_sensor(sensor) if isinstance(sensor, str) else sensor
    if probe not in PROBES:
        raise ValueError(f"unknown probe {probe!r}; valid: {', '.join(PROBES)}")
    spec = mujoco.MjSpec()
    spec.compiler.degree = False
    spec.option.timestep = 0.002
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    pad_body = spec.worldbody.add_body(name="pad")
    pad = add_tactile_pad(spec, pad_body, sensor, "pad")
    body = spec.worldbody.add_body(name="probe")
    for i, axis in enumerate(("x", "y", "z")):
        ax = [0.0, 0.0, 0.0]
        ax[i] = 1.0
        body.add_joint(name=f"probe_{axis}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=ax, damping=20.0)
    if probe == "sphere":
        geom = dict(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.006, 0, 0])
        bottom = 0.006
    elif probe == "edge":
        c = np.cos(np.pi / 8)
        geom = dict(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.004, 0.008, 0.004],
                    quat=[c, 0.0, np.sin(np.pi / 8), 0.0])
        bottom = 0.004 * np.sqrt(2.0)
    elif probe == "cylinder":
        c = np.cos(np.pi / 4)
        geom = dict(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.004, 0.008, 0], quat=[c, c, 0.0, 0.0])
        bottom = 0.004
    else:  # peg
        geom = dict(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.003, 0.010, 0])
        bottom = 0.010
    body.add_geom(name="probe", mass=0.05, rgba=[0.8, 0.3, 0.2, 1.0], **geom)
    act = spec.add_actuator(name="push", target="probe_z", trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.gainprm[0] = 1.0
    model = spec.compile()
    data = mujoco.MjData(model)
    return ProbeScene(sensor=sensor, probe=probe, model=model, data=data, pad=pad,
                      reader=TouchReader(model, [pad]), bottom=float(bottom))


def probe_frames(sensor: SensorSpec | str, probe: str, depths_mm, shear_mm: float = 0.4,
                 shear_steps: int = 8) -> tuple[list[np.ndarray], list[str]]:
    """Noise-free observations of the probe at each depth, then one frame at the deepest depth
    after dragging the probe ``shear_mm`` along pad +x (if ``shear_mm`` > 0). Returns the
    observation arrays and a caption per frame."""
    scene = build_probe_scene(sensor, probe)
    sensor = scene.sensor
    depths_mm = [float(d) for d in depths_mm]
    bad = [d for d in depths_mm if not (np.isfinite(d) and 0.0 <= d <= sensor.max_depth_mm)]
    if bad:
        raise ValueError(f"probe depths must be finite and within the {sensor.name} gel's 0-{sensor.max_depth_mm:g} mm "
                         f"(max_depth_mm), got {bad}")
    if not (np.isfinite(shear_mm) and shear_mm >= 0):
        raise ValueError(f"shear_mm must be finite and >= 0, got {shear_mm}")
    tracker = ShearTracker(sensor, 1)
    frames, captions = [], []

    def render(reading: TouchReading, shear: np.ndarray) -> np.ndarray:
        if sensor.kind == "optical":
            return render_optical(sensor, reading.depth, shear, None)[0]
        # kinematic placement: MuJoCo's instantaneous contact force is no static load, so the
        # pressure map uses the sensor's own stiffness (Winkler) magnitude
        return render_pressure(sensor, reading.depth, None, None)[0][0]

    for d in depths_mm:
        tracker.reset()
        reading = scene.place(d * 1e-3)
        frames.append(render(reading, tracker.update(reading)))
        captions.append(f"{d:g} mm")
    if shear_mm > 0 and len(depths_mm):
        d = max(depths_mm) * 1e-3
        tracker.reset()
        for k in range(shear_steps + 1):
            reading = scene.place(d, x_m=shear_mm * 1e-3 * k / shear_steps)
            shear = tracker.update(reading)
        frames.append(render(reading, shear))
        captions.append(f"{max(depths_mm):g} mm, +x {shear_mm:g} mm")
    return frames, captions


def _colormap(p: np.ndarray, size: int = 240) -> np.ndarray:
    """Pressure map (R, C) in [0, 1] -> (size, size * C / R, 3) uint8, nearest-upscaled,
    black-red-yellow-white."""
    r, c = p.shape
    scale = max(1, size // r)
    v = np.clip(np.repeat(np.repeat(p, scale, 0), scale, 1), 0, 1)
    rgb = np.stack([np.clip(3 * v, 0, 1), np.clip(3 * v - 1, 0, 1), np.clip(3 * v - 2, 0, 1)], -1)
    return (rgb * 255 + 0.5).astype(np.uint8)


def write_png(path: str | Path, img: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 image as PNG (PIL when installed, else a minimal encoder)."""
    img = np.ascontiguousarray(img, dtype=np.uint8)
    try:
        from PIL import Image

        Image.fromarray(img).save(path)
        return
    except ImportError:
        pass
    h, w = img.shape[:2]
    raw = b"".join(b"\x00" + img[i].tobytes() for i in range(h))

    def chunk(tag: bytes, body: bytes) -> bytes:
        return (len(body).to_bytes(4, "big") + tag + body
                + (zlib.crc32(tag + body) & 0xFFFFFFFF).to_bytes(4, "big"))

    header = w.to_bytes(4, "big") + h.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    Path(path).write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header)
                           + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def render_probe_strip(sensor_name: str, probe: str = "sphere", depths_mm=(0.25, 0.5, 1.0, 1.5),
                       out_png: str | Path = "tactile_strip.png", shear_mm: float = 0.4) -> np.ndarray:
    """Press ``probe`` into a ``sensor_name`` pad at each of ``depths_mm`` (plus one frame
    dragged ``shear_mm`` along +x) and write the tactile images side by side to ``out_png``.
    Returns the strip (H, W, 3) uint8."""
    sensor = get_sensor(sensor_name)
    if not sensor.has_touch:
        raise ValueError(f"sensor {sensor_name!r} has no touch to render")
    frames, _ = probe_frames(sensor, probe, list(depths_mm), shear_mm)
    if sensor.kind == "pressure":
        frames = [_colormap(f) for f in frames]
    h = max(f.shape[0] for f in frames)
    gap = np.full((h, 4, 3), 255, np.uint8)
    parts = []
    for f in frames:
        pad = np.zeros((h, f.shape[1], 3), np.uint8)
        pad[: f.shape[0]] = f
        parts += [pad, gap]
    strip = np.concatenate(parts[:-1], axis=1)
    write_png(out_png, strip)
    return strip

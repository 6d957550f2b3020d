"""Domain randomisation of the optical image: what one draw holds, the ranges it is drawn from.

:class:`OpticalVariation` is one draw (lighting gain per channel, marker grid offset and
rotation, noise level), pure data; :func:`sample_variation` draws one from
:class:`VariationRanges` with the caller's ``numpy.random.Generator``. Applying a variation is
the renderer's part: pass it as ``variation`` to :func:`tacbench.sensors.optical.render_optical`
or :func:`~tacbench.sensors.optical.reference_image` (the moved marker grid:
:func:`~tacbench.sensors.optical.marker_positions`). This module does not import the renderer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .spec import SensorSpec


def _finite(x, what: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"OpticalVariation: {what} must be a number, got {x!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"OpticalVariation: {what} must be finite, got {x!r}")
    return v


@dataclass(frozen=True)
class OpticalVariation:
    """One draw of the optical image's domain randomisation (pure data, hashable).

    Fields (the defaults change nothing):
        light_gain: multiplies the image intensity, one float for all channels or (r, g, b):
            the LEDs' brightness, so the background, the shading and the markers scale alike
            (markers are lit too). Applied before noise and rounding. An approximation: a real
            LED change also alters the shading's shape slightly, not only its scale.
        marker_offset_px: (dx, dy) shift of the marker grid in image pixels (columns, rows).
        marker_rotation_rad: rotation of the marker grid about the image centre, from +x
            (columns) towards +y (rows). The grid keeps its rows x cols markers: markers moved
            past the image edge are clipped, no new ones come in (keep offsets below about half
            a marker pitch). Marker displacement under contact is sampled at the moved centres.
        noise_std: pixel noise std (levels) replacing ``spec.noise_std``; None keeps the spec's.
            Noise is drawn only when the renderer gets an ``rng``.
    """

    light_gain: float | tuple[float, float, float] = 1.0
    marker_offset_px: tuple[float, float] = (0.0, 0.0)
    marker_rotation_rad: float = 0.0
    noise_std: float | None = None

    def __post_init__(self) -> None:
        gain = self.light_gain
        if isinstance(gain, (list, tuple, np.ndarray)):
            if len(gain) != 3:
                raise ValueError(f"OpticalVariation: light_gain must be a float or 3 floats, got {gain!r}")
            gain = tuple(_finite(g, "light_gain") for g in gain)
            bad = min(gain) < 0
        else:
            gain = _finite(gain, "light_gain")
            bad = gain < 0
        if bad:
            raise ValueError(f"OpticalVariation: light_gain must be >= 0, got {self.light_gain!r}")
        object.__setattr__(self, "light_gain", gain)
        off = self.marker_offset_px
        if not isinstance(off, (list, tuple, np.ndarray)) or len(off) != 2:
            raise ValueError(f"OpticalVariation: marker_offset_px must be (dx, dy), got {off!r}")
        object.__setattr__(self, "marker_offset_px", tuple(_finite(o, "marker_offset_px") for o in off))
        object.__setattr__(self, "marker_rotation_rad", _finite(self.marker_rotation_rad, "marker_rotation_rad"))
        if self.noise_std is not None:
            std = _finite(self.noise_std, "noise_std")
            if std < 0:
                raise ValueError(f"OpticalVariation: noise_std must be >= 0 or None, got {self.noise_std!r}")
            object.__setattr__(self, "noise_std", std)

    @property
    def gain_rgb(self) -> tuple[float, float, float]:
        g = self.light_gain
        return g if isinstance(g, tuple) else (g, g, g)

    @property
    def moves_markers(self) -> bool:
        return self.marker_offset_px != (0.0, 0.0) or self.marker_rotation_rad != 0.0


@dataclass(frozen=True)
class VariationRanges:
    """Uniform ranges :func:`sample_variation` draws from.

    light_gain: (low, high) of each gain; per_channel_gain: one gain per channel (True) or one
    for all; marker_offset_px: dx, dy each uniform in +-this (pixels); marker_rotation_rad:
    uniform in +-this; noise_scale: (low, high) factor on ``spec.noise_std``. Zero-width ranges
    (e.g. ``light_gain=(1, 1)``, ``marker_offset_px=0``) switch a part off.
    """

    light_gain: tuple[float, float] = (0.85, 1.15)
    per_channel_gain: bool = True
    marker_offset_px: float = 2.0
    marker_rotation_rad: float = 0.02
    noise_scale: tuple[float, float] = (0.5, 1.5)

    def __post_init__(self) -> None:
        for name in ("light_gain", "noise_scale"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 <= lo <= hi):
                raise ValueError(f"VariationRanges: {name} must be (low, high) with 0 <= low <= high, "
                                 f"got {getattr(self, name)!r}")
            object.__setattr__(self, name, (float(lo), float(hi)))
        for name in ("marker_offset_px", "marker_rotation_rad"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"VariationRanges: {name} must be a finite half-width >= 0, got {v!r}")


def sample_variation(spec: SensorSpec, rng: np.random.Generator,
                     ranges: VariationRanges | None = None) -> OpticalVariation:
    """Draw an :class:`OpticalVariation` for the optical sensor ``spec`` from ``ranges``
    (default :class:`VariationRanges`). Uses exactly one ``rng.random(7)`` draw whatever the
    ranges (3 gains, dx, dy, rotation, noise), so streams stay aligned when ranges change."""
    if spec.kind != "optical":
        raise ValueError(f"sensor {spec.name!r} is not optical")
    r = VariationRanges() if ranges is None else ranges
    u = rng.random(7)
    lo, hi = r.light_gain
    g = lo + (hi - lo) * u[:3]
    gain = tuple(float(x) for x in g) if r.per_channel_gain else float(g[0])
    off = r.marker_offset_px * (2 * u[3:5] - 1)
    nlo, nhi = r.noise_scale
    return OpticalVariation(light_gain=gain, marker_offset_px=(float(off[0]), float(off[1])),
                            marker_rotation_rad=float(r.marker_rotation_rad * (2 * u[5] - 1)),
                            noise_std=float(spec.noise_std * (nlo + (nhi - nlo) * u[6])))

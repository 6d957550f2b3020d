"""Golden outputs of the tactile renderers: a fixed sphere press through the public render path
(:func:`tacbench.sensors.render_tactile`, noise off) against a small committed reference per
sensor in ``golden/<sensor>.npz`` (read with ``allow_pickle=False``).

The optical references are a 128x160 window around the contact (every second row and column,
64x80x3 uint8) of the 240x320 image; the FlexiTac reference is the whole 16x16 map, without and
with a total normal force. Any change to the rendering (photometric table, gel smoothing,
markers, upsampling, taxel model) fails here; after an intended change, regenerate with::

    python tests/sensors/test_golden.py --update

and commit the new files with the change that explains them.

Tolerance. The renderers are float32 numpy; other CPUs (AMD against Intel, other BLAS kernels)
round matrix products differently, which can move a pixel by one level, and, where a surface
gradient sits on a bin edge of the photometric table, flip one table bin (at most 2.1 levels)
for a few pixels. So an optical image may differ from its reference by at most 3 levels
anywhere and by more than 1 level in at most 0.1% of its values. Real changes exceed that by
far: a 2% wider gel smoothing moves values by up to 6 levels and 0.45% of them by more than 1,
3% larger markers up to 18 levels, a 1% deeper press up to 10. Pressure maps (normalised
float32) must agree within 1e-5 (rounding is about 1e-7; a 1% stiffness or 5% baseline change
moves them by 1e-3 or more).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from tacbench.sensors import get_sensor, pad_grid, render_tactile

GOLDEN = Path(__file__).parent / "golden"
SENSORS = ("gelsight_r15", "gelsight_mini", "flexitac")
WINDOW = (slice(56, 184, 2), slice(80, 240, 2))  # rows, columns of the optical image
OPTICAL_MAX_LEVELS, OPTICAL_MAX_FRACTION_OVER_1 = 3, 1e-3
PRESSURE_ATOL = 1e-5


def _press(spec, radius: float, depth: float, x: float, y: float) -> np.ndarray:
    """(1, h, w) indentation (m) of a sphere pressed ``depth`` into the pad at (x, y) (m)."""
    X, Y = pad_grid(spec)
    cap = np.sqrt(np.maximum(radius**2 - (X - x) ** 2 - (Y - y) ** 2, 0.0)) - (radius - depth)
    return np.maximum(cap, 0.0)[None]


def render(name: str) -> np.ndarray:
    """The reference rendering of ``name``: off-centre (so an axis swap or flip shows), with a
    lateral shear under the contact for the optical sensors (it moves the markers)."""
    spec = get_sensor(name)
    if spec.kind == "optical":
        depth = _press(spec, 5e-3, 0.8e-3, 1.0e-3, -0.5e-3)
        shear = np.zeros(depth.shape + (2,))
        shear[depth > 0] = (0.3e-3, -0.1e-3)
        return render_tactile(spec, depth, shear, None)[0][WINDOW]
    depth = _press(spec, 10e-3, 1.5e-3, 4e-3, -3e-3)
    return np.concatenate([render_tactile(spec, depth, None, None),
                           render_tactile(spec, depth, None, None, np.array([3.0]))])


def compare(name: str, image: np.ndarray, reference: np.ndarray) -> None:
    """Raise AssertionError if ``image`` is not ``reference`` within the stated tolerance."""
    assert image.shape == reference.shape and image.dtype == reference.dtype, (image.shape, reference.shape)
    diff = np.abs(image.astype(np.float64) - reference.astype(np.float64))
    if image.dtype == np.uint8:
        over = float((diff > 1).mean())
        assert diff.max() <= OPTICAL_MAX_LEVELS and over <= OPTICAL_MAX_FRACTION_OVER_1, (
            f"{name}: rendering changed: max |diff| {diff.max():.0f} levels (allowed {OPTICAL_MAX_LEVELS}), "
            f"{100 * over:.3f}% of values off by more than 1 (allowed {100 * OPTICAL_MAX_FRACTION_OVER_1:.1f}%); "
            "if intended: python tests/sensors/test_golden.py --update")
    else:
        assert diff.max() <= PRESSURE_ATOL, (
            f"{name}: rendering changed: max |diff| {diff.max():.2e} (allowed {PRESSURE_ATOL:.0e}); "
            "if intended: python tests/sensors/test_golden.py --update")


def load(name: str) -> np.ndarray:
    with np.load(GOLDEN / f"{name}.npz", allow_pickle=False) as f:
        return f["image"]


@pytest.mark.parametrize("name", SENSORS)
def test_rendering_matches_its_golden_reference(name):
    compare(name, render(name), load(name))


def test_the_tolerance_catches_a_small_change():
    """The comparison is not vacuous: a 2% wider gel smoothing and a 1% stiffer taxel fail it."""
    import dataclasses

    from tacbench.sensors import optical

    spec = get_sensor("gelsight_r15")
    wider = dataclasses.replace(spec, gel_sigma_mm=spec.gel_sigma_mm * 1.02)
    depth = _press(spec, 5e-3, 0.8e-3, 1.0e-3, -0.5e-3)
    with pytest.raises(AssertionError, match="rendering changed"):
        compare("gelsight_r15", optical.render_optical(wider, depth)[0][WINDOW],
                optical.render_optical(spec, depth)[0][WINDOW])
    flexi = get_sensor("flexitac")
    stiffer = dataclasses.replace(flexi, stiffness_n_per_m=flexi.stiffness_n_per_m * 1.01)
    depth = _press(flexi, 10e-3, 1.5e-3, 4e-3, -3e-3)
    with pytest.raises(AssertionError, match="rendering changed"):
        compare("flexitac", render_tactile(stiffer, depth, None, None), render_tactile(flexi, depth, None, None))


if __name__ == "__main__":
    if sys.argv[1:] != ["--update"]:
        sys.exit("usage: python tests/sensors/test_golden.py --update  (rewrites tests/sensors/golden/*.npz)")
    GOLDEN.mkdir(exist_ok=True)
    for name in SENSORS:
        image = render(name)
        np.savez_compressed(GOLDEN / f"{name}.npz", image=image)
        print(f"{GOLDEN / name}.npz: {image.shape} {image.dtype}, {(GOLDEN / f'{name}.npz').stat().st_size} bytes")

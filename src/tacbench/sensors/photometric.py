"""Gradient-to-RGB tables and background images for the optical (GelSight) renderer.

A table is ``lut[iy, ix] -> (dR, dG, dB)``: the change of intensity (8-bit levels, float32) of
a pixel whose gel surface has gradient ``(gx, gy) = (ix - c, iy - c) * step`` relative to a flat
gel, with ``c = (G - 1) / 2`` and the flat entry ``lut[c, c]`` exactly zero, so an untouched pad
renders as its background exactly. Gradients are of the gel surface height towards the camera
(pad -z), per pad axis (x = columns, y = rows), dimensionless.

Two sources:

* ``builtin``: three coloured lights (red, green, blue) at 120 degrees around the pad, 35 degrees
  above the gel plane, Lambertian gel; the background is the flat gel under the same lights with
  a mild vignette. A model, not a calibration of a real sensor.
* Taxim calibration (``polycalib.npz`` + ``dataPack.npz``), as shipped by the MIT-licensed
  ``taxim`` wheel for the GelSight and the GelSight Mini: a polynomial in pixel position per
  (gradient magnitude, direction) bin. We evaluate it at the image centre (the per-position
  variation of the calibration is dropped, an approximation) and use the recorded no-contact
  frame as background.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

LUT_BINS = 257        # gradient bins per axis (odd: the centre bin is gradient 0)
LUT_MAX_GRAD = 2.0    # |gx|, |gy| covered by the table; steeper gradients clip


def lut_step() -> float:
    return 2 * LUT_MAX_GRAD / (LUT_BINS - 1)


def _grad_grid() -> tuple[np.ndarray, np.ndarray]:
    g = (np.arange(LUT_BINS) - (LUT_BINS - 1) / 2) * lut_step()
    gx, gy = np.meshgrid(g, g)  # gx varies along columns (ix), gy along rows (iy)
    return gx, gy


_LIGHT_AZIMUTH_DEG = (90.0, 210.0, 330.0)   # red, green, blue, from pad +x towards +y
_LIGHT_ELEVATION_DEG = 35.0
_BASE_RGB = np.array([112.0, 128.0, 140.0])  # flat gel intensity (levels)
_GAIN = np.array([150.0, 135.0, 155.0])      # levels per unit change of n . l


def _lights() -> np.ndarray:
    az = np.deg2rad(np.array(_LIGHT_AZIMUTH_DEG))
    el = np.deg2rad(_LIGHT_ELEVATION_DEG)
    # the lights sit on the camera side (pad -z) and shine onto the gel
    return np.stack([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), -np.full(3, np.sin(el))], axis=1)


def builtin_lut() -> np.ndarray:
    """(G, G, 3) float32 intensity change for the built-in three-light model."""
    gx, gy = _grad_grid()
    # the gel surface sits at z = -g(x, y) (g: height towards the camera, gradient (gx, gy));
    # its unit normal facing the camera is (-gx, -gy, -1) / norm
    n = np.stack([-gx, -gy, -np.ones_like(gx)], axis=-1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    L = _lights()
    shade = np.clip(n @ L.T, 0.0, None)                 # (G, G, 3) Lambert per light
    flat = np.clip(np.array([0.0, 0.0, -1.0]) @ L.T, 0.0, None)
    lut = (shade - flat) * _GAIN
    c = (LUT_BINS - 1) // 2
    lut -= lut[c, c]
    return lut.astype(np.float32)


def builtin_background(shape: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) float32 background: flat gel, each light brighter on its own side, vignette."""
    h, w = shape
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    u = (x + 0.5) / w * 2 - 1
    v = (y + 0.5) / h * 2 - 1
    L = _lights()
    side = np.stack([u * L[i, 0] + v * L[i, 1] for i in range(3)], axis=-1) / np.cos(np.deg2rad(_LIGHT_ELEVATION_DEG))
    vignette = 1.0 - 0.12 * (u ** 2 + v ** 2)
    bg = _BASE_RGB * (1.0 + 0.12 * side) * vignette[..., None]
    return np.round(bg).astype(np.float32)


def taxim_folder(calibration: str) -> Path:
    """Folder of a calibration name ``taxim:gelsight`` / ``taxim:gelsight_mini`` (needs the
    ``taxim`` package) or a path to a folder holding ``polycalib.npz``."""
    if calibration.startswith("taxim:"):
        from tacbench._deps import require

        require("taxim", "Taxim calibration files")
        from taxim.calibration import CALIB_ROOT

        folder = Path(CALIB_ROOT) / calibration.split(":", 1)[1]
    else:
        folder = Path(calibration)
    if not (folder / "polycalib.npz").is_file():
        raise FileNotFoundError(f"no polycalib.npz in {folder}")
    return folder


def load_arrays(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Numeric arrays ``keys`` from an ``.npz`` file, never unpickling: a calibration file is
    data from outside the package, and an object array in it could run code when loaded with
    ``allow_pickle=True``. Object arrays and missing keys raise ValueError naming the file."""
    with np.load(path, allow_pickle=False) as data:
        missing = [k for k in keys if k not in data.files]
        if missing:
            raise ValueError(f"{path}: missing arrays {missing} (has {sorted(data.files)})")
        out = {}
        for k in keys:
            try:
                arr = data[k]
            except ValueError as exc:  # numpy refuses object arrays without allow_pickle
                raise ValueError(f"{path}: array {k!r} is an object (pickled) array; calibration files "
                                 f"must hold plain numeric arrays, and pickles are never loaded") from exc
            if not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
                raise ValueError(f"{path}: array {k!r} has dtype {arr.dtype}, expected a numeric array")
            out[k] = arr
    return out


def taxim_lut(folder: Path) -> np.ndarray:
    """(G, G, 3) float32 table from a Taxim ``polycalib.npz`` evaluated at the image centre."""
    data = load_arrays(folder / "polycalib.npz", ("grad_r", "grad_g", "grad_b"))
    # Taxim stores the channels as grad_r = blue, grad_b = red (its images are BGR)
    coef = np.stack([data["grad_b"], data["grad_g"], data["grad_r"]], axis=-1)  # (mag, dir, 6, 3)
    nb = coef.shape[0]
    xc, yc = 320.0, 240.0   # centre of the 640 x 480 calibration image
    feat = np.array([xc * xc, yc * yc, xc * yc, xc, yc, 1.0])
    table = np.einsum("mdkc,k->mdc", coef, feat)           # (mag, dir, 3), intensity 0..255
    gx, gy = _grad_grid()
    mag = np.arctan(np.hypot(gx, gy))
    direction = np.arctan2(gy, gx)
    i_mag = np.clip(np.floor(mag / (0.5 * np.pi / (nb - 1))).astype(int), 0, nb - 1)
    i_dir = np.clip(np.floor((direction + np.pi) / (2 * np.pi / (nb - 1))).astype(int), 0, nb - 1)
    lut = table[i_mag, i_dir]
    c = (LUT_BINS - 1) // 2
    lut = lut - lut[c, c]
    return lut.astype(np.float32)


def taxim_background(folder: Path, shape: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) float32: the recorded no-contact frame, BGR -> RGB, area-resampled to shape."""
    f0 = load_arrays(folder / "dataPack.npz", ("f0",))["f0"][..., ::-1].astype(np.float64)
    H, W = f0.shape[:2]
    h, w = shape
    ry = _area_matrix(H, h)
    rx = _area_matrix(W, w)
    rows = (ry @ f0.reshape(H, W * 3)).reshape(h, W, 3)
    out = np.einsum("yXc,xX->yxc", rows, rx, optimize=True)
    return np.round(out).astype(np.float32)


def _area_matrix(n_in: int, n_out: int) -> np.ndarray:
    """(n_out, n_in) area-averaging resampling matrix."""
    edges = np.linspace(0, n_in, n_out + 1)
    m = np.zeros((n_out, n_in))
    for i in range(n_out):
        a, b = edges[i], edges[i + 1]
        for j in range(int(np.floor(a)), int(np.ceil(b))):
            m[i, j] = min(b, j + 1) - max(a, j)
        m[i] /= m[i].sum()
    return m


@lru_cache(maxsize=16)
def tables(calibration: str, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(lut (G, G, 3), background (H, W, 3)) float32 for a calibration name and image shape."""
    if calibration == "builtin":
        return builtin_lut(), builtin_background(shape)
    folder = taxim_folder(calibration)
    bg = taxim_background(folder, shape) if (folder / "dataPack.npz").is_file() else builtin_background(shape)
    return taxim_lut(folder), bg

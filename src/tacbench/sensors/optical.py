"""Batched GelSight renderer (numpy): depth + shear at the native grid -> 8-bit RGB images.

Pipeline per image (all steps are approximations of the real optics, chosen for speed):

1. gel: the indentation is clipped to ``max_depth_mm`` and the gel surface is
   ``g = max(d, G * d)``: it follows the object inside the contact and falls off smoothly
   (Gaussian ``G`` of width ``gel_sigma_mm``, truncated at 4 sigma, zero padding) around it, as
   an elastic layer does;
2. surface gradients of ``g`` at the native grid (central differences);
3. shading: gradient -> RGB change through a lookup table (:mod:`.photometric`), then bilinear
   upsampling of the change to the image and addition to the background;
4. markers: dots at their rest grid moved by the smoothed shear field plus the lateral bulge of
   the indented gel (``-marker_lateral_gain * gel_thickness * grad(G * d)``), drawn as
   anti-aliased dark discs;
5. pixel noise of std ``noise_std`` levels from the caller's ``numpy.random.Generator``:
   Gaussian quantized to 256 equiprobable values (one random byte per pixel channel, so it is
   truncated at +-2.9 std; 3x cheaper than ``standard_normal``), then rounding to uint8.

With zero depth and shear the table's flat entry is exactly zero and the markers sit at rest, so
the image equals :func:`reference_image` bit for bit (noise off). Images without contact take a
fast path (reference + noise).

How it is computed (the dense formulation above, up to float32 rounding, see below):

* support box: outside the contact's bounding box grown by the Gaussian's support
  (``ceil(4 sigma)`` samples) plus 2 samples, the smoothed depth, both gradients and the table
  change are exactly zero, so steps 1-3 run on that box only and the rest of the image is the
  background;
* banded smoothing: on a large box the Gaussian products run in blocks of
  ``BAND_BLOCK`` output rows (columns) that skip the all-zero part of the band matrix;
* at equal depth and image size the bilinear upsampling is the identity and is skipped;
* the marker field is evaluated at the markers' bilinear taps only, not on the whole grid.

Each of these only drops terms that are exactly zero from sums, but BLAS rounds a product of
another shape differently, so the smoothed depth can differ from the dense products by float32
rounding (1 ulp); where a surface gradient sits on a table-bin edge that moves a pixel by one
table step, and a marker edge pixel can round the other way. Measured against the dense
formulation (AMD EPYC, OpenBLAS; 768 images per sensor and grid: random spheres, with and
without shear): max |diff| 1 level at 60x80 (at most 1.4e-7 of the values), 2 levels at
240x320 (at most 5e-7); the golden images are unchanged bit for bit.
``tests/sensors/test_optical_speed.py`` bounds it (<= 3 levels, <= 1e-4 of the values) against
the dense reference. The marker discs' distances are computed in float64, as before.

The per-sensor precomputation (grids, Gaussian and upsampling matrices, the photometric
table, the marker grid, its taps and the drawing of marker discs, the noise table) is
:mod:`.optical_model`'s; this module renders with it.

Domain randomisation (off by default): an :class:`~tacbench.sensors.variation.OpticalVariation`
(lighting gain per channel, marker grid offset and rotation, noise level; defined and sampled in
:mod:`tacbench.sensors.variation`) passed as ``variation`` to :func:`render_optical` or
:func:`reference_image` is applied here (:func:`marker_positions`: the moved marker grid).
``variation=None`` renders exactly as without the feature.

Image axes follow the pad frame (``tacbench.sensors.contact``): columns = pad +x, rows = +y.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .optical_model import (  # noqa: F401  (MARKER_RGB, NOISE_TABLE, draw_markers, to_uint8: re-exported)
    BAND_BLOCK,
    MARKER_RGB,
    NOISE_TABLE,
    OpticalModel,
    Taps,
    draw_markers,
    noise_from_bytes,
    optical_model,
    pixel_noise,
    to_uint8,
)
from .spec import SensorSpec
from .variation import OpticalVariation

# ---------------------------------------------------------------------------------------------
# applying a domain randomisation (the variation itself and its sampling: :mod:`.variation`)


def marker_positions(model: OpticalModel | SensorSpec, variation: OpticalVariation | None = None) -> np.ndarray:
    """(M, 2) float32 rest centres (col, row) of the markers under ``variation`` (None: the
    model's ``markers_px``). The grid is rotated about the image centre, then shifted."""
    if isinstance(model, SensorSpec):
        model = optical_model(model)
    p = model.markers_px
    if variation is None or not variation.moves_markers:
        return p.copy()
    c = np.array([model.W / 2, model.H / 2])
    q = p.astype(np.float64) - c
    cs, sn = math.cos(variation.marker_rotation_rad), math.sin(variation.marker_rotation_rad)
    moved = np.stack([cs * q[:, 0] - sn * q[:, 1], sn * q[:, 0] + cs * q[:, 1]], axis=1)
    return (moved + c + np.asarray(variation.marker_offset_px)).astype(np.float32)


class _Resolved:
    """Per-image arrays of a variation (or a sequence of N): ``gain`` (N, 3) float32 or None
    (all ones), ``noise_std`` (N,), ``rest`` (N, M, 2) marker centres and their ``taps``, or
    None where no image moves its markers."""

    def __init__(self, model: OpticalModel, variation, n: int):
        if isinstance(variation, OpticalVariation):
            vs = [variation] * n
        else:
            vs = list(variation)
            if len(vs) != n:
                raise ValueError(f"got {len(vs)} variations for {n} images")
            for v in vs:
                if not isinstance(v, OpticalVariation):
                    raise TypeError(f"variation must be an OpticalVariation or a sequence of them, got {v!r}")
        gain = np.array([v.gain_rgb for v in vs], np.float32).reshape(n, 3)
        self.gain = None if (gain == 1).all() else gain
        self.noise_std = np.array([model.spec.noise_std if v.noise_std is None else v.noise_std for v in vs])
        if len(model.markers_px) and any(v.moves_markers for v in vs):
            self.rest = np.stack([marker_positions(model, v) for v in vs]).reshape(n, -1, 2)
            self.taps = Taps.at(self.rest, model.H, model.W, model.h, model.w, model.pitch_x, model.pitch_y)
        else:
            self.rest = self.taps = None


def _resolve(model: OpticalModel, variation, n: int) -> _Resolved | None:
    return None if variation is None else _Resolved(model, variation, n)


# ---------------------------------------------------------------------------------------------
# rendering


def reference_image(spec: SensorSpec, variation: OpticalVariation | None = None) -> np.ndarray:
    """(H, W, 3) uint8: background plus markers at rest (what no contact renders, noise off),
    under ``variation`` if given (the same image as a zero-depth :func:`render_optical` with it)."""
    if variation is None:
        return optical_model(spec).reference.copy()
    if not isinstance(variation, OpticalVariation):
        raise TypeError(f"reference_image takes one OpticalVariation, got {variation!r}")
    m = optical_model(spec)
    return render_optical(spec, np.zeros((1, m.h, m.w), np.float32), None, None, variation)[0]


def _to_uint8_inplace(img: np.ndarray) -> np.ndarray:
    """:func:`to_uint8` that may overwrite ``img`` (float32): the same values, no temporaries."""
    img += np.float32(0.5)
    np.clip(img, 0, 255, out=img)
    return img.astype(np.uint8)


def _gradient(g: np.ndarray, pitch: float, axis: int) -> np.ndarray:
    """Central differences along ``axis`` (one-sided at the ends), per metre."""
    out = np.empty_like(g)
    n = g.shape[axis]
    sl = lambda a, b: tuple(slice(a, b) if i == axis else slice(None) for i in range(g.ndim))
    out[sl(1, n - 1)] = (g[sl(2, n)] - g[sl(0, n - 2)]) * np.float32(0.5 / pitch)
    out[sl(0, 1)] = (g[sl(1, 2)] - g[sl(0, 1)]) * np.float32(1.0 / pitch)
    out[sl(n - 1, n)] = (g[sl(n - 1, n)] - g[sl(n - 2, n - 1)]) * np.float32(1.0 / pitch)
    return out


def _gather(values: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """values (N, K) at idx (J,) shared or (N, J) per image -> (N, J)."""
    return values.take(idx, axis=1) if idx.ndim == 1 else np.take_along_axis(values, idx, axis=1)


def _displacement(model: OpticalModel, smooth: np.ndarray, shear: np.ndarray | None, taps: Taps) -> np.ndarray:
    """(N, M, 2) marker displacement (image pixels) from the smoothed depth (N, h, w) and the
    shear (N, h, w, 2), evaluated at the markers' taps only."""
    n = smooth.shape[0]
    s = smooth.reshape(n, -1)
    ux = -model.bulge * ((_gather(s, taps.xp) - _gather(s, taps.xm)) * taps.fx)        # (N, 4M)
    uy = -model.bulge * ((_gather(s, taps.yp) - _gather(s, taps.ym)) * taps.fy)
    if shear is not None and taps.m and shear.any():
        gy_rows = model.gy[taps.rows]
        for k, u in enumerate((ux, uy)):
            sm = np.matmul(np.matmul(gy_rows, shear[..., k].astype(np.float32)), model.gxT)[..., taps.cols]
            if taps.per_image:
                u += sm[np.arange(n)[:, None], taps.rpos, taps.cpos]
            else:
                u += sm[:, taps.rpos, taps.cpos]
    field = np.stack([ux, uy], axis=-1).reshape(n, taps.m, 4, 2)                    # (N, M, 4, 2)
    spec = "nmkc,nmk->nmc" if taps.per_image else "nmkc,mk->nmc"
    return np.einsum(spec, field, taps.w) * model.px_per_m


def marker_displacement(model: OpticalModel, depth: np.ndarray, smooth: np.ndarray,
                        shear: np.ndarray | None, variation=None) -> np.ndarray:
    """(N, M, 2) marker displacement in image pixels (col, row) from the smoothed depth
    ``smooth`` (N, h, w) m and the shear (N, h, w, 2) m.

    ``variation``: an :class:`OpticalVariation` (or one per image) whose moved marker grid is
    sampled instead of ``model.markers_px`` (see :func:`marker_positions`); None: the rest grid.
    """
    n = depth.shape[0]
    smooth = np.asarray(smooth, dtype=np.float32)
    var = _resolve(model, variation, n)
    taps = model.taps if var is None or var.taps is None else var.taps
    return _displacement(model, smooth, shear, taps)


def render_optical(spec: SensorSpec, depth: np.ndarray, shear: np.ndarray | None = None,
                   rng: np.random.Generator | None = None,
                   variation: OpticalVariation | Sequence[OpticalVariation] | None = None) -> np.ndarray:
    """Render GelSight images.

    Args:
        spec: an optical :class:`SensorSpec`.
        depth: (N, h, w) indentation at the native grid ``spec.depth_shape``, metres, >= 0.
        shear: (N, h, w, 2) gel surface displacement (pad x, y), metres, or None.
        rng: noise source; None (or a zero noise std) renders without noise.
        variation: domain randomisation, an :class:`OpticalVariation` for all N images or a
            sequence of N (one per image); None (default) renders without it, bit for bit as
            before it existed. With a variation, noise takes one byte per pixel channel of the
            whole batch from ``rng`` whenever any image's noise std is above zero.

    Returns:
        (N, H, W, 3) uint8 images, ``(H, W) = spec.image_shape[:2]``.
    """
    model = optical_model(spec)
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 3 or depth.shape[1:] != (model.h, model.w):
        raise ValueError(f"depth must be (N, {model.h}, {model.w}), got {depth.shape}")
    n = depth.shape[0]
    if shear is not None:
        shear = np.asarray(shear)
        if shear.shape != depth.shape + (2,):
            raise ValueError(f"shear must be {depth.shape + (2,)}, got {shear.shape}")
        # all-zero shear renders as no shear (the same images); skip converting it
        shear = np.asarray(shear, dtype=np.float32) if shear.any() else None
    var = _resolve(model, variation, n)
    img = np.empty((n, model.H, model.W, 3), np.float32)
    active = (depth > 0).reshape(n, -1).any(1)
    if shear is not None:
        active |= (shear != 0).reshape(n, -1).any(1)
    idle, idx = np.flatnonzero(~active), np.flatnonzero(active)
    if var is None or var.rest is None:
        img[idle] = model.reference_float
    elif len(idle):
        img[idle] = model.background
        draw_markers(model, img, np.zeros((len(idle), len(model.markers_px), 2), np.float32),
                     var.rest[idle], idle)
    if len(idx):
        _render_into(model, img, idx, depth if len(idx) == n else depth[idx],
                     None if shear is None else (shear if len(idx) == n else shear[idx]), var)
    if var is not None and var.gain is not None:
        img *= var.gain[:, None, None, :]
    if rng is not None:
        if var is None:
            if spec.noise_std > 0:
                img += pixel_noise(rng, img.shape, spec.noise_std)
        elif (var.noise_std > 0).any():
            raw, per = rng.bytes(img.size), img[0].size
            for i in np.flatnonzero(var.noise_std > 0):
                img[i] += noise_from_bytes(raw[i * per:(i + 1) * per], var.noise_std[i]).reshape(img.shape[1:])
    return _to_uint8_inplace(img)


def _render_contact(model: OpticalModel, depth: np.ndarray, shear: np.ndarray | None,
                    variation=None) -> np.ndarray:
    """(N, H, W, 3) float32 images of a contact (no noise; the variation's gain applied)."""
    n = depth.shape[0]
    var = _resolve(model, variation, n)
    img = np.empty((n, model.H, model.W, 3), np.float32)
    _render_into(model, img, np.arange(n), np.asarray(depth, np.float32),
                 None if shear is None else np.asarray(shear, np.float32), var)
    if var is not None and var.gain is not None:
        img *= var.gain[:, None, None, :]
    return img


def _band_rows(g: np.ndarray, x: np.ndarray, k0: int, o0: int, o1: int, radius: int) -> np.ndarray:
    """``g[o0:o1, k0:k0 + len(x)] @ x`` for a band matrix ``g`` (zero beyond ``radius`` off the
    diagonal), in blocks of output rows that skip the zero part of the band."""
    k1 = k0 + x.shape[0]
    if o1 - o0 <= 2 * BAND_BLOCK or k1 - k0 <= BAND_BLOCK + 2 * radius:
        return g[o0:o1, k0:k1] @ x
    out = np.empty((o1 - o0, x.shape[1]), np.float32)
    for a in range(o0, o1, BAND_BLOCK):
        b = min(a + BAND_BLOCK, o1)
        ka, kb = max(a - radius, k0), min(b + radius, k1)
        if ka >= kb:
            out[a - o0:b - o0] = 0
        else:
            np.matmul(g[a:b, ka:kb], x[ka - k0:kb - k0], out=out[a - o0:b - o0])
    return out


def _band_cols(x: np.ndarray, g: np.ndarray, k0: int, o0: int, o1: int, radius: int) -> np.ndarray:
    """``x @ g[k0:k0 + x.shape[1], o0:o1]`` for a band matrix ``g``, in blocks of output columns."""
    k1 = k0 + x.shape[1]
    if o1 - o0 <= 2 * BAND_BLOCK or k1 - k0 <= BAND_BLOCK + 2 * radius:
        return x @ g[k0:k1, o0:o1]
    out = np.empty((x.shape[0], o1 - o0), np.float32)
    for a in range(o0, o1, BAND_BLOCK):
        b = min(a + BAND_BLOCK, o1)
        ka, kb = max(a - radius, k0), min(b + radius, k1)
        out[:, a - o0:b - o0] = 0 if ka >= kb else x[:, ka - k0:kb - k0] @ g[ka:kb, a:b]
    return out


def _lut_index(model: OpticalModel, gx: np.ndarray, gy: np.ndarray) -> np.ndarray:
    """Flat table index ``iy * G + ix`` of rounded, clipped gradients (float math, exact for
    integers below 2**24; the same bins as rounding to int32 and clipping)."""
    c = (model.bins - 1) // 2
    tx = gx * model.inv_step
    np.rint(tx, out=tx)
    np.clip(tx, -c, c, out=tx)
    ty = gy * model.inv_step
    np.rint(ty, out=ty)
    np.clip(ty, -c, c, out=ty)
    ty *= np.float32(model.bins)
    ty += tx
    ty += np.float32(c * (model.bins + 1))
    return ty.astype(np.intp)


def _surface_box(model: OpticalModel, dj: np.ndarray):
    """Gel surface of one clipped depth map ``dj`` (h, w) on its support box: ``((e0, e1, f0,
    f1), smooth, gx, gy)`` with the smoothed depth and the surface gradients on rows e0:e1,
    columns f0:f1 (zero everywhere outside), or None without contact. The box is the bounding
    box of ``dj != 0`` grown by the Gaussian's band half-width plus 2 samples, so that its edge
    rows and columns are flat and the one-sided differences there are the central ones."""
    h, w = model.h, model.w
    nz = dj != 0
    rows = np.flatnonzero(nz.any(1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(nz.any(0))
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    py, px = model.ry + 2, model.rx + 2
    e0, e1, f0, f1 = max(r0 - py, 0), min(r1 + py, h), max(c0 - px, 0), min(c1 + px, w)
    t = _band_rows(model.gy, dj[r0:r1, c0:c1], r0, e0, e1, model.ry)    # (e1 - e0, c1 - c0)
    s = _band_cols(t, model.gxT, c0, f0, f1, model.rx)                 # (e1 - e0, f1 - f0)
    g = np.maximum(dj[e0:e1, f0:f1], s)
    return (e0, e1, f0, f1), s, _gradient(g, model.pitch_x, 1), _gradient(g, model.pitch_y, 0)


def _render_into(model: OpticalModel, img: np.ndarray, which: np.ndarray, depth: np.ndarray,
                 shear: np.ndarray | None, var: _Resolved | None) -> None:
    """Write the contact images of ``depth`` (N, h, w) float32 into ``img[which]`` (no gain, no
    noise): shading on each image's support box, markers for all N at once."""
    d = np.minimum(depth, model.max_depth)
    smooth = np.zeros_like(d)
    bg = model.background
    for j, i in enumerate(which):
        img[i] = bg
        box = _surface_box(model, d[j])
        if box is None:
            continue
        (e0, e1, f0, f1), s, gx, gy = box
        smooth[j, e0:e1, f0:f1] = s
        delta = model.lut_flat.take(_lut_index(model, gx, gy), axis=0)       # (e1 - e0, f1 - f0, 3)
        if model.identity_upsample:
            np.add(delta, bg[e0:e1, f0:f1], out=img[i, e0:e1, f0:f1])
        else:
            Y0, Y1 = int(model.up_rows[0][e0:e1].min()), int(model.up_rows[1][e0:e1].max())
            X0, X1 = int(model.up_cols[0][f0:f1].min()), int(model.up_cols[1][f0:f1].max())
            t = np.matmul(delta.transpose(0, 2, 1), model.uxT[f0:f1, X0:X1])      # (eh, 3, nX)
            up = np.matmul(model.uy[Y0:Y1, e0:e1], t.reshape(e1 - e0, 3 * (X1 - X0)))
            np.add(up.reshape(Y1 - Y0, 3, X1 - X0).transpose(0, 2, 1), bg[Y0:Y1, X0:X1],
                   out=img[i, Y0:Y1, X0:X1])
    if var is None or var.taps is None:
        taps, rest = model.taps, None
    else:
        taps, rest = var.taps.subset(which), var.rest[which]
    draw_markers(model, img, _displacement(model, smooth, shear, taps), rest, which)

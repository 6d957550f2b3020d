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
  ``_BAND_BLOCK`` output rows (columns) that skip the all-zero part of the band matrix;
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
from functools import lru_cache

import numpy as np

from . import photometric
from .spec import SensorSpec
from .variation import OpticalVariation

MARKER_RGB = np.array([18.0, 18.0, 22.0], dtype=np.float32)
_BAND_BLOCK = 64   # output rows (columns) per block of a banded Gaussian product


def _noise_table() -> np.ndarray:
    from statistics import NormalDist

    q = np.array([NormalDist().inv_cdf((k + 0.5) / 256) for k in range(256)])
    return (q / q.std()).astype(np.float32)


NOISE_TABLE = _noise_table()  # 256 equiprobable standard-normal quantiles, unit std


def _noise_from_bytes(raw: bytes, std: float) -> np.ndarray:
    """float32 ``NOISE_TABLE[b] * std`` for each byte b of ``raw`` (flat). Looked up two bytes at
    a time (a 65536-entry table of value pairs): the same values, about half the cost."""
    table = NOISE_TABLE * np.float32(std)
    if len(raw) % 2:
        return table.take(np.frombuffer(raw, dtype=np.uint8))
    pairs = np.stack([np.tile(table, 256), np.repeat(table, 256)], axis=1)      # (lo byte, hi byte)
    return pairs.view(np.complex64).ravel().take(np.frombuffer(raw, dtype="<u2")).view(np.float32)


def pixel_noise(rng: np.random.Generator, shape: tuple[int, ...], std: float) -> np.ndarray:
    """float32 noise of ``shape``: unit-std quantized Gaussian (one byte each) times ``std``."""
    n = int(np.prod(shape))
    return _noise_from_bytes(rng.bytes(n), std).reshape(shape)


def _gauss_radius(sigma: float) -> int:
    """Half-width (samples) of :func:`_gauss_matrix`'s band: entries further off are zero."""
    return int(np.ceil(4 * sigma)) if sigma > 0 else 0


def _gauss_matrix(n: int, sigma: float) -> np.ndarray:
    """(n, n) Gaussian smoothing matrix (zero padding), sigma in samples."""
    if sigma <= 0:
        return np.eye(n)
    i = np.arange(n)
    k = np.exp(-0.5 * ((i[:, None] - i[None, :]) / sigma) ** 2)
    k[np.abs(i[:, None] - i[None, :]) > _gauss_radius(sigma)] = 0.0
    return k / (sigma * np.sqrt(2 * np.pi))


def _bilinear_matrix(n_in: int, n_out: int) -> np.ndarray:
    """(n_out, n_in) bilinear upsampling, pixel centres aligned, edges clamped."""
    src = (np.arange(n_out) + 0.5) * n_in / n_out - 0.5
    src = np.clip(src, 0, n_in - 1)
    i0 = np.floor(src).astype(int)
    i1 = np.minimum(i0 + 1, n_in - 1)
    f = src - i0
    m = np.zeros((n_out, n_in))
    m[np.arange(n_out), i0] += 1 - f
    m[np.arange(n_out), i1] += f
    return m


def _column_spans(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each column j of ``m``: the first and one-past-the-last row with m[:, j] != 0."""
    nz = m != 0
    return nz.argmax(0), m.shape[0] - nz[::-1].argmax(0)


class _Taps:
    """Bilinear taps of markers into the native (h, w) grid and the indices the marker field
    needs there. ``idx`` (..., M, 4) flat indices y * w + x and ``w`` (..., M, 4) float32
    weights; with a leading image axis the taps differ per image."""

    def __init__(self, idx: np.ndarray, weights: np.ndarray, h: int, w: int, pitch_x: float, pitch_y: float):
        self.idx, self.w, self.h, self.wd = idx, weights, h, w
        self.pitch_x, self.pitch_y = pitch_x, pitch_y
        self.m = idx.shape[-2]
        self.per_image = idx.ndim == 3
        flat = idx.reshape(idx.shape[:-2] + (-1,))                   # (..., 4M)
        ty, tx = flat // w, flat % w
        # central differences (one-sided at the grid edges), as optical._gradient computes them
        self.xp, self.xm = ty * w + np.minimum(tx + 1, w - 1), ty * w + np.maximum(tx - 1, 0)
        self.yp, self.ym = np.minimum(ty + 1, h - 1) * w + tx, np.maximum(ty - 1, 0) * w + tx
        self.fx = np.where((tx == 0) | (tx == w - 1), np.float32(1.0 / pitch_x), np.float32(0.5 / pitch_x))
        self.fy = np.where((ty == 0) | (ty == h - 1), np.float32(1.0 / pitch_y), np.float32(0.5 / pitch_y))
        # the grid rows and columns the taps touch (the smoothed shear is needed only there)
        self.rows, self.rpos = np.unique(ty, return_inverse=True)
        self.cols, self.cpos = np.unique(tx, return_inverse=True)
        self.rpos, self.cpos = self.rpos.reshape(ty.shape), self.cpos.reshape(tx.shape)

    @classmethod
    def at(cls, markers_px: np.ndarray, H: int, W: int, h: int, w: int, pitch_x: float, pitch_y: float) -> _Taps:
        """Taps of marker centres ``markers_px`` (..., M, 2) float32 (col, row) image pixels;
        native sample j sits at image coordinate (j + 0.5) * W / w."""
        nx = np.clip(markers_px[..., 0] * w / W - 0.5, 0, w - 1)
        ny = np.clip(markers_px[..., 1] * h / H - 0.5, 0, h - 1)
        x0, y0 = np.floor(nx).astype(int), np.floor(ny).astype(int)
        x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
        fx, fy = nx - x0, ny - y0
        idx = np.stack([y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1], -1)
        weights = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], -1).astype(np.float32)
        return cls(idx, weights, h, w, pitch_x, pitch_y)

    def subset(self, images: np.ndarray) -> _Taps:
        if not self.per_image:
            return self
        return _Taps(self.idx[images], self.w[images], self.h, self.wd, self.pitch_x, self.pitch_y)


class OpticalModel:
    """Precomputed constants of one optical sensor (cached per spec by :func:`optical_model`).

    Arrays (float32 unless noted): ``lut`` (G, G, 3), ``background`` (H, W, 3), ``gy`` (h, h)
    and ``gxT`` (w, w) smoothing, ``uy`` (H, h) and ``uxT`` (w, W) upsampling, ``markers_px``
    (M, 2) rest centres (col, row) in image pixels, ``marker_idx`` (M, 4) int and ``marker_w``
    (M, 4) bilinear taps into the native grid, ``reference`` (H, W, 3) uint8. ``ry``, ``rx``:
    half-widths (samples) of the smoothing bands; ``identity_upsample``: depth grid = image.
    """

    def __init__(self, spec: SensorSpec):
        if spec.kind != "optical":
            raise ValueError(f"sensor {spec.name!r} is not optical")
        self.spec = spec
        H, W = spec.image_shape[:2]
        h, w = spec.depth_shape
        self.H, self.W, self.h, self.w = H, W, h, w
        self.lut, self.background = photometric.tables(spec.calibration, (H, W))
        self.lut_flat = self.lut.reshape(-1, 3)
        self.bins = self.lut.shape[0]
        self.inv_step = np.float32(1.0 / photometric.lut_step())
        px_mm, py_mm = spec.depth_pitch_mm
        self.pitch_x, self.pitch_y = px_mm * 1e-3, py_mm * 1e-3
        self.gy = _gauss_matrix(h, spec.gel_sigma_mm / py_mm).astype(np.float32)
        self.gxT = _gauss_matrix(w, spec.gel_sigma_mm / px_mm).T.astype(np.float32).copy()
        self.ry, self.rx = _gauss_radius(spec.gel_sigma_mm / py_mm), _gauss_radius(spec.gel_sigma_mm / px_mm)
        self.uy = _bilinear_matrix(h, H).astype(np.float32)
        self.uxT = _bilinear_matrix(w, W).T.astype(np.float32).copy()
        self.identity_upsample = (h, w) == (H, W)
        self.up_rows = _column_spans(self.uy)        # native row -> span of image rows it feeds
        self.up_cols = _column_spans(self.uxT.T)     # native column -> span of image columns
        self.max_depth = np.float32(spec.max_depth_mm * 1e-3)
        self.px_per_m = np.float32(1e3 / spec.mm_per_px)
        self.bulge = np.float32(spec.marker_lateral_gain * spec.gel_thickness_m)
        # markers: a centred grid, one per cell of a rows x cols tiling of the sensing area
        rows, cols = spec.marker_grid
        if rows:
            cx = (np.arange(cols) + 0.5) * W / cols
            cy = (np.arange(rows) + 0.5) * H / rows
            mx, my = np.meshgrid(cx, cy)
            self.markers_px = np.stack([mx.ravel(), my.ravel()], axis=1).astype(np.float32)
        else:
            self.markers_px = np.zeros((0, 2), np.float32)
        self.radius_px = np.float32(spec.marker_radius_mm / spec.mm_per_px)
        self.patch = int(2 * np.ceil(self.radius_px + 1) + 1)
        self.taps = _Taps.at(self.markers_px, H, W, h, w, self.pitch_x, self.pitch_y)
        self.marker_idx, self.marker_w = self.taps.idx, self.taps.w
        ref = self.background[None].copy()
        draw_markers(self, ref, np.zeros((1, len(self.markers_px), 2), np.float32))
        self.reference_float = ref[0]
        self.reference = to_uint8(ref)[0]


@lru_cache(maxsize=32)
def optical_model(spec: SensorSpec) -> OpticalModel:
    return OpticalModel(spec)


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
            self.taps = _Taps.at(self.rest, model.H, model.W, model.h, model.w, model.pitch_x, model.pitch_y)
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


def to_uint8(img: np.ndarray) -> np.ndarray:
    """Round float levels to uint8 (round half up, clipped to 0..255)."""
    return np.clip(img + np.float32(0.5), 0, 255).astype(np.uint8)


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


def _displacement(model: OpticalModel, smooth: np.ndarray, shear: np.ndarray | None, taps: _Taps) -> np.ndarray:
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


def draw_markers(model: OpticalModel, img: np.ndarray, disp: np.ndarray, rest: np.ndarray | None = None,
                 images: np.ndarray | None = None) -> None:
    """Composite marker discs displaced by ``disp`` (N, M, 2) px into ``img`` (B, H, W, 3)
    float32, in place. ``rest``: (N, M, 2) rest centres (default ``model.markers_px``);
    ``images``: the N images of ``img`` to draw into (default all, N = B)."""
    n, m = disp.shape[:2]
    if m == 0 or n == 0:
        return
    H, W, P = model.H, model.W, model.patch
    centre = (model.markers_px[None] if rest is None else rest) + disp       # (N, M, 2)
    origin = np.floor(centre).astype(np.int64) - P // 2
    k = np.arange(P)
    cols = origin[..., 0, None] + k                                          # (N, M, P)
    rows = origin[..., 1, None] + k
    dx = cols + np.float32(0.5) - centre[..., 0, None]
    dy = rows + np.float32(0.5) - centre[..., 1, None]
    dist = np.sqrt(dy[..., :, None] ** 2 + dx[..., None, :] ** 2)            # (N, M, P, P)
    alpha = np.clip(model.radius_px + np.float32(0.5) - dist, 0, 1).astype(np.float32)
    keep = (alpha > 0) & ((rows >= 0) & (rows < H))[..., :, None] & ((cols >= 0) & (cols < W))[..., None, :]
    which = np.arange(n) if images is None else np.asarray(images)
    line = (which[:, None, None] * H + rows) * W                             # (N, M, P)
    flat = (line[..., :, None] + cols[..., None, :])[keep]
    a = alpha[keep][:, None]
    pix = img.reshape(-1, 3)
    old = pix.take(flat, axis=0)
    old *= 1 - a
    old += MARKER_RGB * a
    pix[flat] = old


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
                img[i] += _noise_from_bytes(raw[i * per:(i + 1) * per], var.noise_std[i]).reshape(img.shape[1:])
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
    if o1 - o0 <= 2 * _BAND_BLOCK or k1 - k0 <= _BAND_BLOCK + 2 * radius:
        return g[o0:o1, k0:k1] @ x
    out = np.empty((o1 - o0, x.shape[1]), np.float32)
    for a in range(o0, o1, _BAND_BLOCK):
        b = min(a + _BAND_BLOCK, o1)
        ka, kb = max(a - radius, k0), min(b + radius, k1)
        if ka >= kb:
            out[a - o0:b - o0] = 0
        else:
            np.matmul(g[a:b, ka:kb], x[ka - k0:kb - k0], out=out[a - o0:b - o0])
    return out


def _band_cols(x: np.ndarray, g: np.ndarray, k0: int, o0: int, o1: int, radius: int) -> np.ndarray:
    """``x @ g[k0:k0 + x.shape[1], o0:o1]`` for a band matrix ``g``, in blocks of output columns."""
    k1 = k0 + x.shape[1]
    if o1 - o0 <= 2 * _BAND_BLOCK or k1 - k0 <= _BAND_BLOCK + 2 * radius:
        return x @ g[k0:k1, o0:o1]
    out = np.empty((x.shape[0], o1 - o0), np.float32)
    for a in range(o0, o1, _BAND_BLOCK):
        b = min(a + _BAND_BLOCK, o1)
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

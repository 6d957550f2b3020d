"""Batched GelSight renderer (numpy): depth + shear at the native grid -> 8-bit RGB images.

Pipeline per image (all steps are approximations of the real optics, chosen for speed):

1. gel: the indentation is clipped to ``max_depth_mm`` and the gel surface is
   ``g = max(d, G * d)``: it follows the object inside the contact and falls off smoothly
   (Gaussian ``G`` of width ``gel_sigma_mm``) around it, as an elastic layer does;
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

Image axes follow the pad frame (``tacbench.sensors.contact``): columns = pad +x, rows = +y.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import photometric
from .spec import SensorSpec

MARKER_RGB = np.array([18.0, 18.0, 22.0], dtype=np.float32)


def _noise_table() -> np.ndarray:
    from statistics import NormalDist

    q = np.array([NormalDist().inv_cdf((k + 0.5) / 256) for k in range(256)])
    return (q / q.std()).astype(np.float32)


NOISE_TABLE = _noise_table()  # 256 equiprobable standard-normal quantiles, unit std


def pixel_noise(rng: np.random.Generator, shape: tuple[int, ...], std: float) -> np.ndarray:
    """float32 noise of ``shape``: unit-std quantized Gaussian (one byte each) times ``std``."""
    n = int(np.prod(shape))
    idx = np.frombuffer(rng.bytes(n), dtype=np.uint8)
    return (NOISE_TABLE * np.float32(std)).take(idx).reshape(shape)


def _gauss_matrix(n: int, sigma: float) -> np.ndarray:
    """(n, n) Gaussian smoothing matrix (zero padding), sigma in samples."""
    if sigma <= 0:
        return np.eye(n)
    i = np.arange(n)
    k = np.exp(-0.5 * ((i[:, None] - i[None, :]) / sigma) ** 2)
    k[np.abs(i[:, None] - i[None, :]) > int(np.ceil(4 * sigma))] = 0.0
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


class OpticalModel:
    """Precomputed constants of one optical sensor (cached per spec by :func:`optical_model`).

    Arrays (float32 unless noted): ``lut`` (G, G, 3), ``background`` (H, W, 3), ``gy`` (h, h)
    and ``gxT`` (w, w) smoothing, ``uy`` (H, h) and ``uxT`` (w, W) upsampling, ``markers_px``
    (M, 2) rest centres (col, row) in image pixels, ``marker_idx`` (M, 4) int and ``marker_w``
    (M, 4) bilinear taps into the native grid, ``reference`` (H, W, 3) uint8.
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
        self.uy = _bilinear_matrix(h, H).astype(np.float32)
        self.uxT = _bilinear_matrix(w, W).T.astype(np.float32).copy()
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
        # bilinear taps of each marker into the native grid (native sample j sits at image
        # coordinate (j + 0.5) * W / w)
        nx = np.clip(self.markers_px[:, 0] * w / W - 0.5, 0, w - 1)
        ny = np.clip(self.markers_px[:, 1] * h / H - 0.5, 0, h - 1)
        x0, y0 = np.floor(nx).astype(int), np.floor(ny).astype(int)
        x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
        fx, fy = nx - x0, ny - y0
        self.marker_idx = np.stack([y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1], 1)
        self.marker_w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy], 1).astype(np.float32)
        ref = self.background[None].copy()
        draw_markers(self, ref, np.zeros((1, len(self.markers_px), 2), np.float32))
        self.reference_float = ref[0]
        self.reference = to_uint8(ref)[0]


@lru_cache(maxsize=32)
def optical_model(spec: SensorSpec) -> OpticalModel:
    return OpticalModel(spec)


def reference_image(spec: SensorSpec) -> np.ndarray:
    """(H, W, 3) uint8: background plus markers at rest (what no contact renders, noise off)."""
    return optical_model(spec).reference.copy()


def to_uint8(img: np.ndarray) -> np.ndarray:
    """Round float levels to uint8 (round half up, clipped to 0..255)."""
    return np.clip(img + np.float32(0.5), 0, 255).astype(np.uint8)


def _gradient(g: np.ndarray, pitch: float, axis: int) -> np.ndarray:
    """Central differences along ``axis`` (one-sided at the ends), per metre."""
    out = np.empty_like(g)
    n = g.shape[axis]
    sl = lambda a, b: tuple(slice(a, b) if i == axis else slice(None) for i in range(g.ndim))
    out[sl(1, n - 1)] = (g[sl(2, n)] - g[sl(0, n - 2)]) * np.float32(0.5 / pitch)
    out[sl(0, 1)] = (g[sl(1, 2)] - g[sl(0, 1)]) * np.float32(1.0 / pitch)
    out[sl(n - 1, n)] = (g[sl(n - 1, n)] - g[sl(n - 2, n - 1)]) * np.float32(1.0 / pitch)
    return out


def marker_displacement(model: OpticalModel, depth: np.ndarray, smooth: np.ndarray,
                        shear: np.ndarray | None) -> np.ndarray:
    """(N, M, 2) marker displacement in image pixels (col, row) from the smoothed depth
    ``smooth`` (N, h, w) m and the shear (N, h, w, 2) m."""
    n = depth.shape[0]
    ux = -model.bulge * _gradient(smooth, model.pitch_x, 2)
    uy = -model.bulge * _gradient(smooth, model.pitch_y, 1)
    if shear is not None:
        sx = shear[..., 0].astype(np.float32)
        sy = shear[..., 1].astype(np.float32)
        ux += model.gy @ sx @ model.gxT
        uy += model.gy @ sy @ model.gxT
    field = np.stack([ux.reshape(n, -1), uy.reshape(n, -1)], axis=-1)        # (N, h*w, 2)
    taps = field[:, model.marker_idx]                                        # (N, M, 4, 2)
    return np.einsum("nmkc,mk->nmc", taps, model.marker_w) * model.px_per_m


def draw_markers(model: OpticalModel, img: np.ndarray, disp: np.ndarray) -> None:
    """Composite marker discs displaced by ``disp`` (N, M, 2) px into ``img`` (N, H, W, 3)
    float32, in place."""
    n, m = disp.shape[:2]
    if m == 0:
        return
    H, W, P = model.H, model.W, model.patch
    centre = model.markers_px[None] + disp                                   # (N, M, 2)
    origin = np.floor(centre).astype(np.int64) - P // 2
    k = np.arange(P)
    cols = origin[..., 0, None] + k                                          # (N, M, P)
    rows = origin[..., 1, None] + k
    dx = cols + np.float32(0.5) - centre[..., 0, None]
    dy = rows + np.float32(0.5) - centre[..., 1, None]
    dist = np.sqrt(dy[..., :, None] ** 2 + dx[..., None, :] ** 2)            # (N, M, P, P)
    alpha = np.clip(model.radius_px + np.float32(0.5) - dist, 0, 1).astype(np.float32)
    rr = np.broadcast_to(rows[..., :, None], alpha.shape)
    cc = np.broadcast_to(cols[..., None, :], alpha.shape)
    nn = np.broadcast_to(np.arange(n)[:, None, None, None], alpha.shape)
    keep = (alpha > 0) & (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
    flat = (nn[keep] * H + rr[keep]) * W + cc[keep]
    a = alpha[keep][:, None]
    pix = img.reshape(-1, 3)
    pix[flat] = pix[flat] * (1 - a) + MARKER_RGB * a


def render_optical(spec: SensorSpec, depth: np.ndarray, shear: np.ndarray | None = None,
                   rng: np.random.Generator | None = None) -> np.ndarray:
    """Render GelSight images.

    Args:
        spec: an optical :class:`SensorSpec`.
        depth: (N, h, w) indentation at the native grid ``spec.depth_shape``, metres, >= 0.
        shear: (N, h, w, 2) gel surface displacement (pad x, y), metres, or None.
        rng: noise source; None (or ``spec.noise_std == 0``) renders without noise.

    Returns:
        (N, H, W, 3) uint8 images, ``(H, W) = spec.image_shape[:2]``.
    """
    model = optical_model(spec)
    depth = np.asarray(depth, dtype=np.float32)
    if depth.ndim != 3 or depth.shape[1:] != (model.h, model.w):
        raise ValueError(f"depth must be (N, {model.h}, {model.w}), got {depth.shape}")
    n = depth.shape[0]
    if shear is not None:
        shear = np.asarray(shear, dtype=np.float32)
        if shear.shape != depth.shape + (2,):
            raise ValueError(f"shear must be {depth.shape + (2,)}, got {shear.shape}")
    img = np.empty((n, model.H, model.W, 3), np.float32)
    active = (depth > 0).reshape(n, -1).any(1)
    if shear is not None:
        active |= (shear != 0).reshape(n, -1).any(1)
    img[~active] = model.reference_float
    idx = np.flatnonzero(active)
    if len(idx):
        img[idx] = _render_contact(model, depth[idx], None if shear is None else shear[idx])
    if rng is not None and spec.noise_std > 0:
        img += pixel_noise(rng, img.shape, spec.noise_std)
    return to_uint8(img)


def _render_contact(model: OpticalModel, depth: np.ndarray, shear: np.ndarray | None) -> np.ndarray:
    n, h, w = depth.shape
    d = np.minimum(depth, model.max_depth)
    smooth = model.gy @ d @ model.gxT                                        # (N, h, w)
    g = np.maximum(d, smooth)
    gx = _gradient(g, model.pitch_x, 2)
    gy = _gradient(g, model.pitch_y, 1)
    c = (model.bins - 1) // 2
    ix = np.clip(np.rint(gx * model.inv_step).astype(np.int32) + c, 0, model.bins - 1)
    iy = np.clip(np.rint(gy * model.inv_step).astype(np.int32) + c, 0, model.bins - 1)
    delta = model.lut_flat[iy * model.bins + ix]                             # (N, h, w, 3)
    # upsample: along w (channels moved before w), then along h
    t = np.matmul(delta.transpose(0, 1, 3, 2), model.uxT)                    # (N, h, 3, W)
    up = np.matmul(model.uy, t.reshape(n, h, 3 * model.W))                   # (N, H, 3*W)
    img = up.reshape(n, model.H, 3, model.W).transpose(0, 1, 3, 2) + model.background
    draw_markers(model, img, marker_displacement(model, d, smooth, shear))
    return img

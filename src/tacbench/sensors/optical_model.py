"""The optical sensor model, precomputed once per sensor (:func:`optical_model`): image and
depth-grid sizes, the gel's Gaussian and the upsampling matrices, the photometric table and
background, the marker grid and its bilinear taps, and the pixel-noise table. The renderer
(:mod:`.optical`) applies it; its pipeline and approximations are described there."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import photometric
from .spec import SensorSpec

MARKER_RGB = np.array([18.0, 18.0, 22.0], dtype=np.float32)
BAND_BLOCK = 64   # output rows (columns) per block of a banded Gaussian product


def _noise_table() -> np.ndarray:
    from statistics import NormalDist

    q = np.array([NormalDist().inv_cdf((k + 0.5) / 256) for k in range(256)])
    return (q / q.std()).astype(np.float32)


NOISE_TABLE = _noise_table()  # 256 equiprobable standard-normal quantiles, unit std


def noise_from_bytes(raw: bytes, std: float) -> np.ndarray:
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
    return noise_from_bytes(rng.bytes(n), std).reshape(shape)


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


class Taps:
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
    def at(cls, markers_px: np.ndarray, H: int, W: int, h: int, w: int, pitch_x: float, pitch_y: float) -> Taps:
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

    def subset(self, images: np.ndarray) -> Taps:
        if not self.per_image:
            return self
        return Taps(self.idx[images], self.w[images], self.h, self.wd, self.pitch_x, self.pitch_y)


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
        self.taps = Taps.at(self.markers_px, H, W, h, w, self.pitch_x, self.pitch_y)
        self.marker_idx, self.marker_w = self.taps.idx, self.taps.w
        ref = self.background[None].copy()
        draw_markers(self, ref, np.zeros((1, len(self.markers_px), 2), np.float32))
        self.reference_float = ref[0]
        self.reference = to_uint8(ref)[0]


@lru_cache(maxsize=32)
def optical_model(spec: SensorSpec) -> OpticalModel:
    return OpticalModel(spec)


def to_uint8(img: np.ndarray) -> np.ndarray:
    """Round float levels to uint8 (round half up, clipped to 0..255)."""
    return np.clip(img + np.float32(0.5), 0, 255).astype(np.uint8)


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

"""Torch path of the GelSight renderer (CPU or CUDA), the same pipeline as
:mod:`tacbench.sensors.optical` on tensors, in its dense form (full-grid products; the numpy
path's support boxes and banded smoothing are not ported).

Agreement with numpy (noise off, float32 both): on CPU here the two paths differ in about 1e-7
of the values, by one level (80 presses per sensor, numpy's support boxes round the smoothed
depth differently from the dense products). Summation order can differ between BLAS libraries and devices, so a pixel
within rounding of a half level, or a surface gradient on a table-bin boundary, may differ by
one level or one table step (a few levels). Stated and tested tolerance: mean |diff| < 0.05
levels, at most 0.5% of pixels differ, none by more than 8 levels. No contact renders the
reference image exactly on both paths.

Noise: drawn with a ``torch.Generator`` seeded from the caller's numpy Generator (one draw per
call), so it is reproducible from the same seed but not equal to the numpy path's noise.

Domain randomisation: ``variation`` (an :class:`~tacbench.sensors.variation.OpticalVariation` or
one per image) is supported as on the numpy path: gain, moved marker grid and noise std. With
a variation that moves the markers every image takes the contact path (a no-contact image is
then the contact render of zero depth, which is the varied reference image).
"""

from __future__ import annotations

import numpy as np

from .optical import MARKER_RGB, NOISE_TABLE, _resolve, optical_model
from .spec import SensorSpec

_CONSTS: dict = {}


def _consts(spec: SensorSpec, device, torch):
    key = (spec, str(device))
    c = _CONSTS.get(key)
    if c is None:
        m = optical_model(spec)
        t = lambda a: torch.as_tensor(np.ascontiguousarray(a), device=device)
        c = {
            "m": m, "lut": t(m.lut_flat), "bg": t(m.background), "ref": t(m.reference_float),
            "gy": t(m.gy), "gxT": t(m.gxT), "uy": t(m.uy), "uxT": t(m.uxT),
            "markers": t(m.markers_px), "midx": t(m.marker_idx.astype(np.int64)), "mw": t(m.marker_w),
            "mrgb": t(MARKER_RGB), "noise": t(NOISE_TABLE),
        }
        _CONSTS[key] = c
    return c


def _gradient(torch, g, pitch: float, dim: int):
    n = g.shape[dim]
    out = torch.empty_like(g)
    out.narrow(dim, 1, n - 2).copy_((g.narrow(dim, 2, n - 2) - g.narrow(dim, 0, n - 2)) * np.float32(0.5 / pitch))
    out.narrow(dim, 0, 1).copy_((g.narrow(dim, 1, 1) - g.narrow(dim, 0, 1)) * np.float32(1.0 / pitch))
    out.narrow(dim, n - 1, 1).copy_((g.narrow(dim, n - 1, 1) - g.narrow(dim, n - 2, 1)) * np.float32(1.0 / pitch))
    return out


def _draw_markers(torch, c, img, disp, rest=None):
    m = c["m"]
    n, k = disp.shape[:2]
    if k == 0:
        return
    H, W, P = m.H, m.W, m.patch
    centre = (c["markers"][None] if rest is None else rest) + disp
    origin = torch.floor(centre).to(torch.int64) - P // 2
    ar = torch.arange(P, device=img.device)
    cols = origin[..., 0, None] + ar
    rows = origin[..., 1, None] + ar
    dx = cols.to(torch.float32) + 0.5 - centre[..., 0, None]
    dy = rows.to(torch.float32) + 0.5 - centre[..., 1, None]
    dist = torch.sqrt(dy[..., :, None] ** 2 + dx[..., None, :] ** 2)
    alpha = torch.clamp(float(m.radius_px) + 0.5 - dist, 0, 1)
    rr = rows[..., :, None].expand(alpha.shape)
    cc = cols[..., None, :].expand(alpha.shape)
    nn = torch.arange(n, device=img.device)[:, None, None, None].expand(alpha.shape)
    keep = (alpha > 0) & (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
    flat = (nn[keep] * H + rr[keep]) * W + cc[keep]
    a = alpha[keep][:, None]
    pix = img.view(-1, 3)
    pix[flat] = pix[flat] * (1 - a) + c["mrgb"] * a


def render_optical_torch(spec: SensorSpec, depth, shear=None, rng: np.random.Generator | None = None,
                         device=None, variation=None):
    """Torch version of :func:`tacbench.sensors.optical.render_optical`.

    Args:
        depth: (N, h, w) metres, numpy array or tensor. shear: (N, h, w, 2) metres or None.
        rng: numpy Generator seeding the noise; None renders without noise.
        device: torch device (default: that of ``depth`` if a tensor, else CPU).
        variation: an ``OpticalVariation`` for all images, a sequence of N, or None (none).

    Returns:
        (N, H, W, 3) torch.uint8 tensor on ``device``.
    """
    from tacbench._deps import require

    torch = require("torch", "the torch tactile renderer")
    if device is None:
        device = depth.device if isinstance(depth, torch.Tensor) else torch.device("cpu")
    c = _consts(spec, device, torch)
    m = c["m"]
    depth = torch.as_tensor(depth, dtype=torch.float32, device=device)
    if depth.ndim != 3 or tuple(depth.shape[1:]) != (m.h, m.w):
        raise ValueError(f"depth must be (N, {m.h}, {m.w}), got {tuple(depth.shape)}")
    n = depth.shape[0]
    if shear is not None:
        shear = torch.as_tensor(shear, dtype=torch.float32, device=device)
        if tuple(shear.shape) != tuple(depth.shape) + (2,):
            raise ValueError(f"shear must be {tuple(depth.shape) + (2,)}, got {tuple(shear.shape)}")
    var = _resolve(m, variation, n)
    rest = taps = None
    if var is not None and var.rest is not None:
        rest = torch.as_tensor(var.rest, device=device)
        taps = (torch.as_tensor(var.taps.idx.astype(np.int64), device=device),
                torch.as_tensor(var.taps.w, device=device))
    with torch.no_grad():
        active = (depth > 0).reshape(n, -1).any(1)
        if shear is not None:
            active |= (shear != 0).reshape(n, -1).any(1)
        if rest is not None:
            active[:] = True
        img = c["ref"].expand(n, m.H, m.W, 3).clone()
        idx = torch.nonzero(active).flatten()
        if idx.numel():
            sub = None if rest is None else (rest[idx], taps[0][idx], taps[1][idx])
            img[idx] = _render_contact(torch, c, depth[idx], None if shear is None else shear[idx], sub)
        if var is not None and var.gain is not None:
            img *= torch.as_tensor(var.gain, device=device)[:, None, None, :]
        std = np.full(n, float(spec.noise_std)) if var is None else var.noise_std
        if rng is not None and (std > 0).any():
            gen = torch.Generator(device=device)
            gen.manual_seed(int(rng.integers(0, 2**63 - 1)))
            b = torch.randint(0, 256, img.shape, generator=gen, device=device, dtype=torch.uint8)
            if var is None:
                img += (c["noise"] * float(spec.noise_std))[b.long()]
            else:
                scale = torch.as_tensor(std.astype(np.float32), device=device)[:, None, None, None]
                img += c["noise"][b.long()] * scale
        return torch.clamp(img + 0.5, 0, 255).to(torch.uint8)


def _render_contact(torch, c, depth, shear, moved=None):
    """moved: None (rest grid) or (rest (N, M, 2), tap indices (N, M, 4), tap weights (N, M, 4))."""
    m = c["m"]
    n, h, w = depth.shape
    d = torch.clamp(depth, max=float(m.max_depth))
    smooth = c["gy"] @ d @ c["gxT"]
    g = torch.maximum(d, smooth)
    gx = _gradient(torch, g, m.pitch_x, 2)
    gy = _gradient(torch, g, m.pitch_y, 1)
    mid = (m.bins - 1) // 2
    ix = torch.clamp(torch.round(gx * float(m.inv_step)).to(torch.int64) + mid, 0, m.bins - 1)
    iy = torch.clamp(torch.round(gy * float(m.inv_step)).to(torch.int64) + mid, 0, m.bins - 1)
    delta = c["lut"][iy * m.bins + ix]                                   # (N, h, w, 3)
    t = delta.permute(0, 1, 3, 2) @ c["uxT"]                             # (N, h, 3, W)
    up = c["uy"] @ t.reshape(n, h, 3 * m.W)                              # (N, H, 3W)
    img = up.reshape(n, m.H, 3, m.W).permute(0, 1, 3, 2) + c["bg"]
    # markers
    bulge = float(m.bulge)
    ux = -bulge * _gradient(torch, smooth, m.pitch_x, 2)
    uy = -bulge * _gradient(torch, smooth, m.pitch_y, 1)
    if shear is not None:
        ux = ux + c["gy"] @ shear[..., 0] @ c["gxT"]
        uy = uy + c["gy"] @ shear[..., 1] @ c["gxT"]
    field = torch.stack([ux.reshape(n, -1), uy.reshape(n, -1)], dim=-1)
    if moved is None:
        taps = field[:, c["midx"]]                                       # (N, M, 4, 2)
        disp = torch.einsum("nmkc,mk->nmc", taps, c["mw"]) * float(m.px_per_m)
    else:
        rest, midx, mw = moved
        taps = field[torch.arange(n, device=field.device)[:, None, None], midx]
        disp = torch.einsum("nmkc,nmk->nmc", taps, mw) * float(m.px_per_m)
    img = img.contiguous()
    _draw_markers(torch, c, img, disp, None if moved is None else rest)
    return img

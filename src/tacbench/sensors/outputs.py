"""Tactile output modes besides the sensor's image: depth, marker flow, force field, summary.

Pure batched functions of the raw touch of N pads (:class:`~tacbench.sensors.TouchReading`
depth and normal force, the :class:`~tacbench.sensors.ShearTracker` field); the env picks one
with ``tactile_mode`` (:data:`MODES`). All arrays are in the pad frame
(:mod:`tacbench.sensors.contact`): x = pad +x (image columns), y = pad +y (image rows).

Force model (an approximation, stated). MuJoCo's contact forces on the pad are the ground
truth of the totals; the sensor model only distributes them over the taxels.

* Normal: the total normal force ``F`` is spread over the native depth grid in proportion to
  the indentation, ``f_i = F * d_i / sum(d)`` (a Winkler bed; the same distribution as the
  FlexiTac map, :mod:`.pressure`).
* Shear: the pattern comes from the gel's stick displacement ``u_i``
  (:mod:`.shear`) with each taxel's tangential stiffness taken equal to its normal stiffness,
  ``p_i = f_i * u_i / d_i`` (a taxel at its stick limit ``|u_i| = mu * d_i`` carries
  ``mu * f_i``). That bristle model knows nothing of the load (a static grasp's sub-millimetre
  creep saturates it: 14 N of net shear on a held 0.6 N cube, measured), so it is scaled by
  ``s = min(1, |T| / |sum(p)|)`` against MuJoCo's total friction force on the pad ``T``, and
  the remainder ``T - s * sum(p)`` is spread in proportion to the normal load: the net shear
  equals ``T`` exactly, and the pattern (twist, rim slip) keeps its shape.
"""

from __future__ import annotations

import numpy as np

from .spec import SensorSpec

#: ``tactile_mode`` values: ``image`` is the sensor's own output (optical RGB or FlexiTac map).
MODES = ("image", "depth", "marker_flow", "force_field", "summary")

#: Channels of one pad's ``summary`` vector, in order, with units.
SUMMARY_FIELDS = (
    "contact_area_mm2",   # taxels with depth > 0, times the taxel area
    "centroid_x_mm",      # centroid of the contact patch (area-weighted), pad frame; 0 if none
    "centroid_y_mm",
    "normal_force_n",     # total contact normal force on the pad (MuJoCo's)
    "shear_force_x_n",    # net shear force of the force field, pad frame
    "shear_force_y_n",
)

#: Channels of the ``force_field`` map: normal, then shear x and y, newtons per taxel.
FORCE_FIELD_CHANNELS = ("normal_n", "shear_x_n", "shear_y_n")

#: Channels of one marker's ``marker_flow`` row: displacement (col, row) in image pixels and
#: ``visible`` (0 where the marker was dropped, its displacement then reads 0).
MARKER_FLOW_CHANNELS = ("dx_px", "dy_px", "visible")


def check_mode(spec: SensorSpec, mode: str) -> None:
    """Raise ValueError unless ``mode`` is one of :data:`MODES` and ``spec`` can produce it."""
    if mode not in MODES:
        raise ValueError(f"unknown tactile_mode {mode!r}; valid: {list(MODES)}")
    if mode != "image" and not spec.has_touch:
        raise ValueError(f"tactile_mode {mode!r} needs a sensor with touch; sensor {spec.name!r} has none")
    if mode == "marker_flow" and (spec.kind != "optical" or spec.marker_grid[0] == 0):
        raise ValueError(f"tactile_mode 'marker_flow' needs an optical sensor with markers; {spec.name!r} has none")


def grid_shape(spec: SensorSpec) -> tuple[int, int]:
    """(rows, cols) of the ``depth`` and ``force_field`` maps: the native depth grid, or the
    taxel grid of a pressure sensor (its depth samples summed per taxel)."""
    return tuple(spec.image_shape) if spec.kind == "pressure" else tuple(spec.depth_shape)


def output_shape(spec: SensorSpec, mode: str) -> tuple[int, ...]:
    """Shape of one pad's observation in ``mode`` (``image``: the sensor's own shape)."""
    check_mode(spec, mode)
    if mode == "image":
        return (0,) if spec.kind == "none" else tuple(spec.image_shape)
    if mode == "depth":
        return tuple(spec.depth_shape)
    if mode == "force_field":
        return (*grid_shape(spec), len(FORCE_FIELD_CHANNELS))
    if mode == "summary":
        return (len(SUMMARY_FIELDS),)
    return (spec.marker_grid[0] * spec.marker_grid[1], len(MARKER_FLOW_CHANNELS))


def _grid_sum(spec: SensorSpec, x: np.ndarray) -> np.ndarray:
    """(N, h, w, ...) native samples -> the same summed onto :func:`grid_shape`."""
    if spec.kind != "pressure":
        return x
    r, c = spec.image_shape
    n, h, w = x.shape[:3]
    return x.reshape(n, r, h // r, c, w // c, *x.shape[3:]).sum(axis=(2, 4))


def _check(spec: SensorSpec, depth: np.ndarray, shear: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    depth = np.asarray(depth, np.float64)
    if depth.ndim != 3 or depth.shape[1:] != tuple(spec.depth_shape):
        raise ValueError(f"depth must be (N, {spec.depth_shape[0]}, {spec.depth_shape[1]}), got {depth.shape}")
    shear = np.zeros(depth.shape + (2,)) if shear is None else np.asarray(shear, np.float64)
    if shear.shape != depth.shape + (2,):
        raise ValueError(f"shear must be {depth.shape + (2,)}, got {shear.shape}")
    return np.maximum(depth, 0.0), shear


def force_field(spec: SensorSpec, depth: np.ndarray, shear: np.ndarray | None,
                normal_force: np.ndarray, tangential_force: np.ndarray | None = None) -> np.ndarray:
    """(N, rows, cols, 3) float32 per-taxel force [N]: normal, shear x, shear y (module
    docstring), on :func:`grid_shape`, pad frame.

    normal_force: (N,) total normal force per pad; tangential_force: (N, 2) total friction
    force per pad (``TouchReading.tangential_force``), or None for the bare bristle pattern.
    Where any taxel is indented the channels sum to those totals; where none is, the field
    is 0 whatever the forces (a contact outside the sensing area)."""
    d, u = _check(spec, depth, shear)
    n = len(d)
    total = d.reshape(n, -1).sum(1)
    load = np.asarray(normal_force, np.float64).reshape(n)
    scale = np.divide(load, total, out=np.zeros(n), where=total > 0)         # N per metre of depth
    fn = d * scale[:, None, None]
    ft = u * scale[:, None, None, None]                                      # p_i = f_i * u_i / d_i
    if tangential_force is not None:
        target = np.asarray(tangential_force, np.float64).reshape(n, 2) * (total > 0)[:, None]
        net = ft.reshape(n, -1, 2).sum(1)
        size = np.linalg.norm(net, axis=1)
        s = np.minimum(1.0, np.divide(np.linalg.norm(target, axis=1), size, out=np.zeros(n), where=size > 0))
        share = np.divide(fn, load[:, None, None], out=np.zeros_like(fn), where=load[:, None, None] > 0)
        ft = ft * s[:, None, None, None] + (target - s[:, None] * net)[:, None, None, :] * share[..., None]
    field = np.concatenate([fn[..., None], ft], axis=-1)
    return _grid_sum(spec, field).astype(np.float32)


def contact_summary(spec: SensorSpec, depth: np.ndarray, shear: np.ndarray | None,
                    normal_force: np.ndarray, tangential_force: np.ndarray | None = None) -> np.ndarray:
    """(N, 6) float32 per pad, :data:`SUMMARY_FIELDS`: contact area [mm^2], contact-patch
    centroid x, y [mm], total normal force [N], net shear force x, y [N] (the totals of
    :func:`force_field`, so MuJoCo's forces wherever the sensing area is indented)."""
    from .contact import pad_grid

    d, _ = _check(spec, depth, shear)
    n = len(d)
    px, py = spec.depth_pitch_mm
    touching = d > 0
    count = touching.reshape(n, -1).sum(1)
    X, Y = pad_grid(spec)
    cx = np.divide((touching * X).reshape(n, -1).sum(1), count, out=np.zeros(n), where=count > 0)
    cy = np.divide((touching * Y).reshape(n, -1).sum(1), count, out=np.zeros(n), where=count > 0)
    field = force_field(spec, depth, shear, normal_force, tangential_force).astype(np.float64).reshape(n, -1, 3).sum(1)
    return np.stack([count * px * py, 1e3 * cx, 1e3 * cy, field[:, 0], field[:, 1], field[:, 2]],
                    axis=1).astype(np.float32)


def marker_flow(spec: SensorSpec, depth: np.ndarray, shear: np.ndarray | None,
                rng: np.random.Generator | None = None, dropout: float = 0.0,
                noise_px: float = 0.0, variation=None) -> np.ndarray:
    """(N, M, 3) float32 per-marker displacement from the marker's no-contact position, the one
    the optical image draws: (dx, dy) in image pixels (columns, rows; times ``spec.mm_per_px``
    gives mm on the gel), and ``visible``. Markers are in row-major order of
    ``spec.marker_grid``; their rest centres are :func:`marker_rest_px`.

    ``noise_px``: std of Gaussian position noise added to each visible marker (pixels), as a
    marker tracker's jitter; ``dropout``: probability that a marker is lost in one observation
    (``visible`` 0, displacement 0). Both need ``rng`` and draw from it only when nonzero.
    ``variation``: the image's :class:`~tacbench.sensors.OpticalVariation` (one, or one per
    pad), whose moved marker grid is sampled.
    """
    from .optical import marker_displacement, optical_model

    if spec.kind != "optical" or spec.marker_grid[0] == 0:
        raise ValueError(f"sensor {spec.name!r} has no markers")
    if not 0.0 <= dropout < 1.0 or noise_px < 0:
        raise ValueError(f"need 0 <= dropout < 1 and noise_px >= 0, got {dropout}, {noise_px}")
    if (dropout or noise_px) and rng is None:
        raise ValueError("marker dropout or noise needs an rng")
    d, u = _check(spec, depth, shear)
    model = optical_model(spec)
    d = np.minimum(d, spec.max_depth_mm * 1e-3).astype(np.float32)
    # Dense products on purpose, not the renderer's support-box / banded smoothing
    # (optical._surface_box): the same matrices (sigma, native grid, zero padding), but another
    # float32 summation order, which the bulge's central differences amplify to ~2e-6 px at
    # 60x80 (4e-5 px at 240x320; relative errors above 1e-6, up to 1e-2 near zero), so sharing
    # it would change marker_flow's values.
    disp = marker_displacement(model, d, model.gy @ d @ model.gxT, u.astype(np.float32), variation)
    visible = np.ones(disp.shape[:2], np.float32)
    if noise_px:
        disp = disp + np.float32(noise_px) * rng.standard_normal(disp.shape).astype(np.float32)
    if dropout:
        visible = (rng.random(visible.shape) >= dropout).astype(np.float32)
        disp = disp * visible[..., None]
    return np.concatenate([disp, visible[..., None]], axis=-1).astype(np.float32)


def marker_rest_px(spec: SensorSpec) -> np.ndarray:
    """(M, 2) float32 no-contact marker centres (col, row) in image pixels."""
    from .optical import optical_model

    if spec.kind != "optical":
        raise ValueError(f"sensor {spec.name!r} is not optical")
    return optical_model(spec).markers_px.copy()

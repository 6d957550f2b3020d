"""Offscreen camera rendering with automatic OpenGL backend selection.

MuJoCo's own ``mujoco.Renderer`` picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is
first imported, which makes the choice depend on import order. Here the backend is chosen when the
first camera is made: ``MUJOCO_GL`` if the user set it, otherwise EGL, then OSMesa, each probed in
a short subprocess (PyOpenGL binds one platform per process, so a failed in-process attempt
could not fall back). The choice is exported through ``MUJOCO_GL``/``PYOPENGL_PLATFORM`` so worker
processes inherit it without probing again.
"""

from __future__ import annotations

import os
import subprocess
import sys
import weakref

import mujoco
import numpy as np

_PROBE = (
    "import sys, os; b = sys.argv[1]; os.environ['PYOPENGL_PLATFORM'] = b\n"
    "from importlib import import_module\n"
    "ctx = import_module('mujoco.' + b).GLContext(16, 16); ctx.make_current(); ctx.free()\n"
)
_PACKAGES = {
    "egl": "libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libopengl0",
    "osmesa": "libosmesa6",
}
_backend: str | None = None


def gl_backend() -> str:
    """Return the OpenGL backend in use ('egl', 'osmesa' or 'glfw'), choosing it on first call."""
    global _backend
    if _backend is not None:
        return _backend
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not chosen:
        errors = []
        for candidate in ("egl", "osmesa"):
            proc = subprocess.run(
                [sys.executable, "-c", _PROBE, candidate], capture_output=True, text=True, timeout=60
            )
            if proc.returncode == 0:
                chosen = candidate
                break
            errors.append(f"{candidate}: {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else 'failed'}")
        else:
            raise RuntimeError(
                "No offscreen OpenGL backend works on this machine ("
                + "; ".join(errors)
                + "). Install EGL (Debian/Ubuntu: apt-get install "
                + _PACKAGES["egl"]
                + ") or OSMesa (apt-get install "
                + _PACKAGES["osmesa"]
                + "), or set MUJOCO_GL to a backend that works."
            )
        os.environ["MUJOCO_GL"] = chosen
    if chosen in ("egl", "osmesa"):
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
    _backend = chosen
    return chosen


def _context_class(backend: str):
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.glfw import GLContext
    return GLContext


class CameraRenderer:
    """Renders named cameras of one model to (H, W, 3) uint8 images."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, max_geom: int = 2000):
        if height <= 0 or width <= 0:
            raise ValueError(f"camera size must be positive, got {height}x{width}")
        backend = gl_backend()
        if width > model.vis.global_.offwidth or height > model.vis.global_.offheight:
            raise ValueError(
                f"camera size {height}x{width} exceeds the model's offscreen buffer "
                f"({model.vis.global_.offheight}x{model.vis.global_.offwidth})"
            )
        try:
            self._ctx = _context_class(backend)(width, height)
        except Exception as err:  # a backend that imported but cannot make a context
            pkgs = _PACKAGES.get(backend, "")
            raise RuntimeError(
                f"Could not create an OpenGL context with MUJOCO_GL={backend!r}: {err}. "
                + (f"Install: apt-get install {pkgs}" if pkgs else "Try MUJOCO_GL=egl or osmesa.")
            ) from err
        self._ctx.make_current()
        self.height, self.width = height, width
        self._model = model
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self._option = mujoco.MjvOption()
        self._pert = mujoco.MjvPerturb()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._buf = np.empty((height, width, 3), dtype=np.uint8)
        # Free the GL resources on close() or garbage collection. Not at interpreter exit: the
        # EGL display may already be terminated by then (mujoco.egl's own atexit hook), and the
        # process's GL resources go with the process.
        self._finalizer = weakref.finalize(self, _free, self._mjr, self._ctx)
        self._finalizer.atexit = False

    def render(self, data: mujoco.MjData, camera_id: int) -> np.ndarray:
        """Render camera ``camera_id`` for the current ``data``; returns a new (H, W, 3) uint8."""
        self._ctx.make_current()
        self._camera.fixedcamid = camera_id
        mujoco.mjv_updateScene(
            self._model, data, self._option, self._pert, self._camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._mjr)
        mujoco.mjr_readPixels(self._buf, None, self._rect, self._mjr)
        return np.flipud(self._buf).copy()

    def close(self) -> None:
        self._finalizer()


def _free(mjr: mujoco.MjrContext, ctx) -> None:
    ctx.make_current()
    mjr.free()
    ctx.free()

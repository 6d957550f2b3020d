"""Signed shear of the gel: stick displacement since contact onset, capped by friction.

Model (an approximation, stated): each taxel in contact is an elastic-plastic bristle. Between
two observations the object's material point over the taxel moves by ``du`` in the pad plane
(from the object's rigid motion relative to the pad, rotation included, so twisting gives a
swirl); the taxel's displacement ``u`` accumulates ``du`` and is capped at ``mu * depth`` (where
the tangential load would exceed friction the gel slips, so the rim of a patch slips before its
centre); taxels out of contact relax to zero. ``u`` starts at zero at contact onset and when the
touching body changes. Motion is sampled at the observation rate: reversals inside one control
step are not seen.

Sign: ``u`` is the displacement of the gel surface (and its markers) in the pad frame, in
metres: an object dragged towards pad +x gives ``u[..., 0] > 0``, which moves markers towards
higher image columns.
"""

from __future__ import annotations

import numpy as np

from .contact import TouchReading, pad_grid
from .spec import SensorSpec


class ShearTracker:
    """Shear state of ``n_pads`` pads of ``sensor``; ``update`` once per observation."""

    def __init__(self, sensor: SensorSpec, n_pads: int):
        X, Y = pad_grid(sensor)
        self._pts = np.stack([X, Y, np.zeros_like(X)], axis=-1)  # (H, W, 3)
        self.n_pads = n_pads
        self.shape = sensor.depth_shape
        self.reset()

    def reset(self) -> None:
        """Forget all contact (as at an episode start)."""
        h, w = self.shape
        self._u = np.zeros((self.n_pads, h, w, 2))
        self._body = np.full(self.n_pads, -1, dtype=np.int64)
        self._pos = np.zeros((self.n_pads, 3))
        self._rot = np.tile(np.eye(3), (self.n_pads, 1, 1))

    def get_state(self) -> dict[str, np.ndarray]:
        """A copy of the full state (restoring it with :meth:`set_state` is exact)."""
        return {"u": self._u.copy(), "body": self._body.copy(), "pos": self._pos.copy(),
                "rot": self._rot.copy()}

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        if state["u"].shape != self._u.shape:
            raise ValueError(f"shear state of shape {state['u'].shape}, expected {self._u.shape}")
        self._u = np.array(state["u"], dtype=np.float64)
        self._body = np.array(state["body"], dtype=np.int64)
        self._pos = np.array(state["pos"], dtype=np.float64)
        self._rot = np.array(state["rot"], dtype=np.float64)

    @property
    def shear(self) -> np.ndarray:
        """Current shear (P, H, W, 2), metres, pad frame (a copy)."""
        return self._u.copy()

    def update(self, reading: TouchReading) -> np.ndarray:
        """Advance with a new reading; returns the shear field (P, H, W, 2) in metres."""
        depth = reading.depth
        for k in range(self.n_pads):
            b = reading.body[k]
            if b >= 0 and b == self._body[k]:
                # object-local coordinates of the material now over each taxel, last time ...
                q = (self._pts - self._pos[k]) @ self._rot[k]          # R_prev^T (x - p_prev)
                x_now = q @ reading.obj_rot[k].T + reading.obj_pos[k]   # ... and where it is now
                self._u[k] += (x_now - self._pts)[..., :2]
            else:
                self._u[k] = 0.0
            self._body[k] = b
            self._pos[k] = reading.obj_pos[k]
            self._rot[k] = reading.obj_rot[k]
            cap = reading.friction[k] * depth[k]
            mag = np.sqrt(self._u[k, ..., 0] ** 2 + self._u[k, ..., 1] ** 2)
            scale = np.where(mag > cap, cap / np.maximum(mag, 1e-300), 1.0)
            self._u[k] *= scale[..., None]
            self._u[k][depth[k] <= 0] = 0.0
        return self._u.copy()

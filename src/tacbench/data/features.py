"""The feature spec: what a policy is given (keys, shapes, types), never a task name."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


def kind_of(shape: tuple[int, ...] | list[int], dtype: str) -> str:
    """How a stored per-frame array is served: ``"image"`` for (H, W, C) uint8 with C in
    {1, 3, 4}, ``"map"`` for a 2-D (H, W) array (e.g. a pressure map) or a float (H, W, C)
    array of C channels (e.g. ``tactile_mode="force_field"``: normal, shear x, shear y per
    taxel), ``"low_dim"`` for a vector or scalar."""
    shape = tuple(shape)
    if len(shape) == 3 and dtype == "uint8" and shape[-1] in (1, 3, 4):
        return "image"
    if len(shape) == 2 or (len(shape) == 3 and dtype != "uint8"):
        return "map"
    if len(shape) <= 1:
        return "low_dim"
    raise ValueError(f"cannot serve a feature of shape {shape} and dtype {dtype}")


def modality_of(key: str, source: str, kind: str) -> str:
    """``camera``, ``tactile``, ``state`` or ``action`` (by the env's key convention: tactile
    keys start with ``tactile``; other images are cameras)."""
    if source == "action":
        return "action"
    if key.startswith("tactile"):
        return "tactile"
    return "camera" if kind == "image" else "state"


@dataclass(frozen=True)
class Feature:
    """One served tensor.

    Attributes:
        key: dataset key (``rgb``, ``tactile_left``, ``proprio``, ``action``...).
        shape: shape of one frame as served: images and maps channel-first (C, H, W); vectors (D,).
        dtype: served dtype (``float32``).
        kind: ``image`` (uint8 in store, served in [0, 1]), ``map`` (served as (1, H, W), or (C, H, W)
            for a C-channel map stored as (H, W, C)) or ``low_dim``.
        modality: ``camera``, ``tactile``, ``state`` or ``action``.
        stored_shape: shape of one frame in the store (before resizing / channel-first).
        stored_dtype: dtype in the store.
    """

    key: str
    shape: tuple[int, ...]
    dtype: str
    kind: str
    modality: str
    stored_shape: tuple[int, ...] = ()
    stored_dtype: str = ""


@dataclass(frozen=True)
class FeatureSpec:
    """Everything a policy needs to build its encoders and heads.

    Attributes:
        obs: observation features by key.
        action: the action feature.
        obs_horizon: observation frames per sample (To).
        action_horizon: action steps per sample (Ta).
        action_offset: action window starts at ``t + action_offset`` for anchor step t.
        fps: control rate of the data [Hz].
    """

    obs: Mapping[str, Feature] = field(default_factory=dict)
    action: Feature | None = None
    obs_horizon: int = 1
    action_horizon: int = 1
    action_offset: int = 0
    fps: float = 0.0

    def keys(self, modality: str | None = None, kind: str | None = None) -> list[str]:
        """Observation keys, optionally only of one modality and/or kind."""
        return [k for k, f in self.obs.items()
                if (modality is None or f.modality == modality) and (kind is None or f.kind == kind)]

    def to_dict(self) -> dict[str, Any]:
        def feat(f: Feature) -> dict[str, Any]:
            return {"key": f.key, "shape": list(f.shape), "dtype": f.dtype, "kind": f.kind, "modality": f.modality,
                    "stored_shape": list(f.stored_shape), "stored_dtype": f.stored_dtype}

        return {"obs": {k: feat(f) for k, f in self.obs.items()}, "action": feat(self.action) if self.action else None,
                "obs_horizon": self.obs_horizon, "action_horizon": self.action_horizon,
                "action_offset": self.action_offset, "fps": self.fps}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> FeatureSpec:
        def feat(x: Mapping[str, Any]) -> Feature:
            return Feature(key=x["key"], shape=tuple(x["shape"]), dtype=x["dtype"], kind=x["kind"],
                           modality=x["modality"], stored_shape=tuple(x.get("stored_shape", ())),
                           stored_dtype=x.get("stored_dtype", ""))

        return cls(obs={k: feat(v) for k, v in d["obs"].items()}, action=feat(d["action"]) if d.get("action") else None,
                   obs_horizon=int(d["obs_horizon"]), action_horizon=int(d["action_horizon"]),
                   action_offset=int(d.get("action_offset", 0)), fps=float(d.get("fps", 0.0)))

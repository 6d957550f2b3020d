"""The policy registry: architecture name -> (frozen config class, model class)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

_BUILTIN = "tacbench.policies.architectures"


@dataclass(frozen=True)
class PolicyEntry:
    """Attributes:
        name: registry name (``tacbench train --policy NAME``).
        config_cls: frozen dataclass of the architecture's configuration (its defaults are the
            architecture's default configuration).
        model_cls: ``model_cls(spec, cfg, normalizer=None)`` builds the torch module.
        doc: one line for listings.
    """

    name: str
    config_cls: type
    model_cls: type
    doc: str


_REGISTRY: dict[str, PolicyEntry] = {}


def register_policy(name: str, config_cls: type) -> Callable[[type], type]:
    """Class decorator adding a policy architecture to the registry."""

    def deco(model_cls: type) -> type:
        if name in _REGISTRY and _REGISTRY[name].model_cls is not model_cls:
            raise ValueError(f"policy {name!r} is already registered")
        doc = (model_cls.__doc__ or "").strip().splitlines()[0] if model_cls.__doc__ else ""
        _REGISTRY[name] = PolicyEntry(name, config_cls, model_cls, doc)
        model_cls.policy_name = name
        return model_cls

    return deco


def _load_builtin() -> None:
    import importlib

    importlib.import_module(_BUILTIN)


def list_policies() -> list[str]:
    _load_builtin()
    return sorted(_REGISTRY)


def get_policy(name: str) -> PolicyEntry:
    _load_builtin()
    if name not in _REGISTRY:
        raise ValueError(f"unknown policy {name!r}; registered: {sorted(_REGISTRY)}")
    return _REGISTRY[name]


def make_policy(name: str, spec: Any, cfg: Any = None, normalizer: Any = None):
    """Build policy ``name`` for a FeatureSpec (default config of the architecture unless given)."""
    entry = get_policy(name)
    cfg = entry.config_cls() if cfg is None else cfg
    if not isinstance(cfg, entry.config_cls):
        raise TypeError(f"policy {name!r} takes a {entry.config_cls.__name__}, got {type(cfg).__name__}")
    return entry.model_cls(spec, cfg, normalizer)

"""Field checks for the frozen configs: each names the field and what it must be.

Numbers must be real (``bool`` is not a number here), finite unless stated, and in range;
flags must be real booleans (a truthy string such as ``'no'`` is an error, not ``True``)."""

from __future__ import annotations

import math
import numbers
from typing import Any


def real(name: str, value: Any, low: float | None = None, high: float | None = None, *,
         low_open: bool = False) -> float:
    """A finite real number in [low, high] (``low_open``: (low, high])."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r} ({type(value).__name__})")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if low is not None and (v <= low if low_open else v < low):
        raise ValueError(f"{name} must be {'>' if low_open else '>='} {low}, got {value!r}")
    if high is not None and v > high:
        raise ValueError(f"{name} must be <= {high}, got {value!r}")
    return v


def integer(name: str, value: Any, low: int | None = None) -> int:
    """A whole number (int or numpy integer, not bool or float) >= low."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ValueError(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    if low is not None and value < low:
        raise ValueError(f"{name} must be >= {low}, got {value!r}")
    return int(value)


def flag(name: str, value: Any) -> bool:
    """A boolean (Python or numpy), nothing merely truthy."""
    if type(value).__name__ not in ("bool", "bool_"):
        raise ValueError(f"{name} must be True or False, got {value!r} ({type(value).__name__})")
    return bool(value)

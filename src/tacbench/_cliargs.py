"""Argument types shared by the command-line wrappers of every layer (``tacbench train``,
``tacbench wm train``, ``tacbench eval``, ``tacbench table2``)."""

from __future__ import annotations

import argparse

NOT_GIVEN = object()  # the default of options whose None means something (``--threads torch``)
THREADS_HELP = ("torch intra-op threads of this process (default 1: run one job per core side by side; "
                "'torch': torch's own default of one per core)")


def size(text: str) -> tuple[int, int]:
    """``HxW`` -> (h, w)."""
    h, sep, w = text.lower().partition("x")
    if not sep or not h.strip().isdigit() or not w.strip().isdigit():
        raise argparse.ArgumentTypeError(f"expected HxW, e.g. 32x32, got {text!r}")
    return int(h), int(w)


def threads(text: str) -> int | None:
    """A thread count >= 1, or ``torch`` (None: leave torch's default)."""
    if text.strip().lower() == "torch":
        return None
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a thread count >= 1 or 'torch', got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a thread count >= 1 or 'torch', got {text!r}")
    return n

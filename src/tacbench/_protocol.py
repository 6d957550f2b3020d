"""The seed rules, in one place: collection attempts (``derive_seed``, ``tacbench collect``) and
the frozen evaluation seeds (``eval_env_seed``), with the success statistics shared by
``tacbench eval`` and the world-model protocol (``tacbench wm eval``); see
:mod:`tacbench.data.collect` and :mod:`tacbench.evaluation.policy_eval`.

The two streams cannot meet by construction: a collection seed hashes two entropy words
(base seed, attempt), an evaluation seed three with a fixed first word, so they coincide only by
a 2^-32 chance per pair (``tacbench eval`` also counts overlaps with the training store)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

COLLECT_SEED_RULE = "numpy.random.SeedSequence([base_seed, attempt]).generate_state(1, uint32)[0]"
EVAL_SEED_ENTROPY = 0x7AC_E7A1  # fixed forever for PROTOCOL v1
EVAL_SEED_RULE = "numpy.random.SeedSequence([0x7ACE7A1, seed_index, episode_index]).generate_state(1, uint32)[0]"
CI_METHOD = "t-interval over per-seed success rates: mean +- t(0.975, n-1) * std(ddof=1) / sqrt(n), clipped to [0, 1]"
# Two-sided 95% Student-t quantiles t(0.975, df) for df = 1..30.
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
         2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
         2.045, 2.042)


def derive_seed(base_seed: int, attempt: int) -> int:
    """Seed of attempt ``attempt`` of a collection with ``base_seed`` (independent of task,
    sensor and worker count, so every sensor's dataset of a task replays the same scenes)."""
    if base_seed < 0 or attempt < 0:
        raise ValueError(f"seeds and attempts must be >= 0, got base_seed={base_seed}, attempt={attempt}")
    return int(np.random.SeedSequence([int(base_seed), int(attempt)]).generate_state(1, np.uint32)[0])


def eval_env_seed(seed_index: int, episode: int) -> int:
    """The env reset seed of episode ``episode`` of evaluation seed ``seed_index`` (protocol v1)."""
    if seed_index < 0 or episode < 0:
        raise ValueError(f"seed index and episode must be >= 0, got {seed_index}, {episode}")
    return int(np.random.SeedSequence([EVAL_SEED_ENTROPY, int(seed_index), int(episode)])
               .generate_state(1, np.uint32)[0])


def t_quantile_975(df: int) -> float:
    """Two-sided 95% Student-t quantile (table for df <= 30, Cornish-Fisher expansion above)."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


def seed_stats(rates: list[float], bounds: tuple[float, float] = (0.0, 1.0)) -> dict[str, Any]:
    """Mean, std (ddof=1) and 95% t-interval over per-seed rates, clipped to ``bounds``
    ((-1, 1) for a difference of two rates)."""
    r = np.asarray(rates, dtype=float)
    n = len(r)
    mean = float(r.mean())
    std = float(r.std(ddof=1)) if n > 1 else 0.0
    ci = None
    if n > 1:
        half = t_quantile_975(n - 1) * std / math.sqrt(n)
        ci = [max(bounds[0], mean - half), min(bounds[1], mean + half)]
    return {"per_seed": [float(x) for x in r], "mean": mean, "std": std, "ci95": ci}

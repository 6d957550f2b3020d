"""The seed rules, in one place: collection attempts (``derive_seed``, ``tacbench collect``) and
the frozen evaluation seeds (``eval_env_seed``), with the success statistics shared by
``tacbench eval`` and the world-model protocol (``tacbench wm eval``); see
:mod:`tacbench.data.collect` and :mod:`tacbench.evaluation.policy_eval`.

The two streams cannot meet by construction: a collection seed hashes two entropy words
(base seed, attempt), an evaluation seed three with a fixed first word, so they coincide only by
a 2^-32 chance per pair (``tacbench eval`` also counts overlaps with the training store).

The policy's sampling seed (protocol v2, ``eval_policy_seed``) hashes a different fixed first
word with the same (seed index, episode), so the episodes of one evaluation seed draw
independent sampler noise, and the sampler noise is independent of the scene.

Statistics: per-seed rates with a t-interval over seeds (``seed_stats``), and the pooled rate
over all episodes with a Wilson score interval (``pooled_stats``); ``fisher_exact`` compares two
pooled counts (two-sided)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

COLLECT_SEED_RULE = "numpy.random.SeedSequence([base_seed, attempt]).generate_state(1, uint32)[0]"
EVAL_SEED_ENTROPY = 0x7AC_E7A1  # fixed forever for PROTOCOL v1
EVAL_SEED_RULE = "numpy.random.SeedSequence([0x7ACE7A1, seed_index, episode_index]).generate_state(1, uint32)[0]"
POLICY_SEED_ENTROPY = 0x5A3B1E  # fixed forever for PROTOCOL v2: the policy's sampling seed
POLICY_SEED_RULE = ("numpy.random.SeedSequence([0x5A3B1E, seed_index, episode_index]).generate_state(1, uint32)[0], "
                    "the policy runner reseeded with it at the start of the episode")
POOLED_CI_METHOD = "Wilson score interval (95%, z = 1.96) over all episodes pooled"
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


def eval_policy_seed(seed_index: int, episode: int) -> int:
    """The policy's sampling seed of episode ``episode`` of evaluation seed ``seed_index``
    (protocol v2): a hash of a fixed word and both indices, so every episode draws its own
    sampler noise (under v1 every episode of a seed reused the seed index)."""
    if seed_index < 0 or episode < 0:
        raise ValueError(f"seed index and episode must be >= 0, got {seed_index}, {episode}")
    return int(np.random.SeedSequence([POLICY_SEED_ENTROPY, int(seed_index), int(episode)])
               .generate_state(1, np.uint32)[0])


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> list[float]:
    """Wilson score interval of a binomial proportion (95% at the default ``z``)."""
    if n < 1 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n and n >= 1, got {successes} of {n}")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return [0.0 if successes == 0 else max(0.0, centre - half), 1.0 if successes == n else min(1.0, centre + half)]


def pooled_stats(outcomes: list[bool]) -> dict[str, Any]:
    """Successes, episodes, rate and the Wilson 95% interval of all episodes pooled."""
    n, k = len(outcomes), int(sum(bool(x) for x in outcomes))
    return {"successes": k, "episodes": n, "rate": k / n if n else 0.0,
            "wilson95": wilson_interval(k, n) if n else None}


def fisher_exact(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided Fisher exact test p-value for k1 of n1 against k2 of n2 successes: the sum of
    the hypergeometric probabilities of every table with the same margins that is no more
    likely than the observed one."""
    if not (0 <= k1 <= n1 and 0 <= k2 <= n2):
        raise ValueError(f"need 0 <= k <= n, got {k1}/{n1} and {k2}/{n2}")
    total, succ = n1 + n2, k1 + k2
    if total == 0:
        return 1.0
    lo, hi = max(0, succ - n2), min(succ, n1)

    def logp(k: int) -> float:  # log P(first row has k successes | margins)
        return (math.lgamma(succ + 1) - math.lgamma(k + 1) - math.lgamma(succ - k + 1)
                + math.lgamma(total - succ + 1) - math.lgamma(n1 - k + 1) - math.lgamma(total - succ - n1 + k + 1)
                - math.lgamma(total + 1) + math.lgamma(n1 + 1) + math.lgamma(total - n1 + 1))

    observed = logp(k1)
    p = sum(math.exp(logp(k)) for k in range(lo, hi + 1) if logp(k) <= observed + 1e-9)
    return min(1.0, p)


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

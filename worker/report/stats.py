"""DOC statistics"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from worker.config.sink import (
    OUTCOMES,
)

BOOTSTRAP_RESAMPLES = 10_000


BOOTSTRAP_SEED = 20_240_601  # fixed: the same CSVs always give the same intervals


CONFIDENCE = 0.95


@dataclass(frozen=True)
class Spread:
    """Mean, sample std (NaN for one value), median and quartiles of some values."""

    n: int
    mean: float
    std: float
    median: float
    q25: float
    q75: float


def summarize(values: Iterable[float]) -> Spread:
    array = np.asarray(list(values), dtype=float)
    if array.size == 0:
        nan = float("nan")
        return Spread(0, nan, nan, nan, nan, nan)
    q25, median, q75 = np.percentile(array, [25, 50, 75])
    std = float(array.std(ddof=1)) if array.size > 1 else float("nan")
    return Spread(int(array.size), float(array.mean()), std, float(median), float(q25), float(q75))


def outcome_counts(outcomes: Iterable[str]) -> tuple[int, int, int]:
    """(ok, off_path, left_band) counts; an unknown outcome raises ``ValueError``."""
    counts = dict.fromkeys(OUTCOMES, 0)
    for outcome in outcomes:
        if outcome not in counts:
            raise ValueError(f"outcome: {outcome!r} is not one of {', '.join(OUTCOMES)}")
        counts[outcome] += 1
    ok, off_path, left_band = (counts[name] for name in OUTCOMES)
    return ok, off_path, left_band


def choose_by_validation(validation_costs: Mapping[str, float]) -> str | None:
    """The key with the lowest finite validation cost (ties: the first key in sorted order)."""
    finite = [(cost, key) for key, cost in validation_costs.items() if math.isfinite(cost)]
    return min(finite)[1] if finite else None


def paired_costs(learner: pd.DataFrame, baseline: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(seeds x starts) learner costs and the baseline's costs on the same starts.

    ``learner`` rows: ``run_id``, ``index``, ``cost`` (one run per seed); ``baseline`` rows:
    ``index``, ``cost`` (averaged per index if it has several runs). Only starts that every
    learner seed and the baseline were scored on are kept, in index order.
    """
    table = learner.pivot_table(index="run_id", columns="index", values="cost", aggfunc="mean")
    base = baseline.groupby("index")["cost"].mean()
    common = sorted(i for i in table.columns if i in base.index and table[i].notna().all())
    return table[common].to_numpy(dtype=float), base.loc[common].to_numpy(dtype=float)


@dataclass(frozen=True)
class PairedDifference:
    """Mean over starts of (learner's mean over seeds - baseline), its bootstrap interval at
    ``confidence`` and the bootstrap's two-sided p-value for "the mean difference is 0"."""

    mean: float
    low: float
    high: float
    n_seeds: int
    n_starts: int
    p_value: float = float("nan")
    confidence: float = CONFIDENCE

    @property
    def excludes_zero(self) -> bool:
        return self.high < 0.0 or self.low > 0.0

    @property
    def word(self) -> str:
        """``verdict_word`` of the interval."""
        return verdict_word(self.low, self.high)


BEATS = "beats"
TIES = "ties"
LOSES = "loses"
# Resampled means closer to 0 than this count as 0: identical episodes give exactly equal
# costs, but a mean over seeds of equal floats may round a few ulps away from them.
ZERO_TOLERANCE = 1e-12


def verdict_word(low: float, high: float) -> str:
    """The learner against a rule from the interval of (learner - rule): "beats" (upper end
    below 0), "loses" (lower end above 0), "ties" (the interval contains 0)."""
    if high < 0.0:
        return BEATS
    if low > 0.0:
        return LOSES
    return TIES


def bootstrap_means(
    costs: np.ndarray,
    baseline: np.ndarray,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> np.ndarray:
    """The ``resamples`` resampled mean paired differences of ``paired_bootstrap``."""
    costs = np.asarray(costs, dtype=float)
    baseline = np.asarray(baseline, dtype=float)
    if costs.ndim != 2 or costs.shape[0] == 0 or costs.shape[1] == 0:
        raise ValueError("costs: need a (seeds, starts) array with at least one of each")
    if baseline.shape != (costs.shape[1],):
        raise ValueError("baseline: one cost per start of costs")
    n_seeds, n_starts = costs.shape
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, n_seeds, size=(resamples, n_seeds))
    starts = rng.integers(0, n_starts, size=(resamples, n_starts))
    per_start = costs[seeds].mean(axis=1)  # (resamples, starts): mean over the drawn seeds
    drawn = np.take_along_axis(per_start, starts, axis=1) - baseline[starts]
    means = drawn.mean(axis=1)
    means[np.abs(means) < ZERO_TOLERANCE] = 0.0
    return means


def paired_bootstrap(
    costs: np.ndarray,
    baseline: np.ndarray,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> PairedDifference:
    """d_i = mean_s costs[s, i] - baseline[i]; mean d and a two-level bootstrap interval.

    Each resample draws seeds with replacement, then starts with replacement, and takes the
    mean paired difference over the drawn starts of the drawn seeds' mean; the interval is the
    central ``confidence`` percentile interval of the resampled means, and the p-value twice the
    smaller share of resampled means on either side of 0 (at most 1), so that the interval at
    level 1 - a excludes 0 exactly when the p-value is below a. A fresh generator seeded with
    ``seed`` makes every interval reproducible and independent of the others, and the same
    resamples serve every ``confidence``.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError("confidence: must be within (0, 1)")
    means = bootstrap_means(costs, baseline, resamples, seed)
    costs = np.asarray(costs, dtype=float)
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(means, [tail, 100.0 - tail])
    mean = float((costs.mean(axis=0) - np.asarray(baseline, dtype=float)).mean())
    if abs(mean) < ZERO_TOLERANCE:
        mean = 0.0
    below, above = float(np.mean(means <= 0.0)), float(np.mean(means >= 0.0))
    p_value = min(1.0, 2.0 * min(below, above))
    n_seeds, n_starts = costs.shape
    return PairedDifference(mean, float(low), float(high), n_seeds, n_starts, p_value, confidence)


@dataclass(frozen=True)
class HolmStep:
    """One claim of a family under Holm's step-down procedure."""

    adjusted_p: float  # Holm-adjusted p-value: the claim holds at family-wise level a if < a
    confidence: float  # the level of its Holm-adjusted interval


def holm(p_values: Sequence[float], alpha: float = 1.0 - CONFIDENCE) -> list[HolmStep]:
    """Holm's step-down adjustment of ``p_values`` (in their order) at family-wise ``alpha``.

    Sorted ascending, the claim of rank i (1-based) of m is tested at alpha / (m - i + 1) until
    the first claim that fails; the adjusted p-value is the running maximum of
    (m - i + 1) p_(i), capped at 1. Each claim's interval is taken at level 1 - alpha / (m - r
    + 1), r its rank or, past the first failing claim, that claim's rank: so an adjusted
    interval excludes 0 exactly when the adjusted p-value is below alpha (with
    ``paired_bootstrap``'s p-values). A NaN p-value raises ``ValueError``.
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError("alpha: must be within (0, 1)")
    if any(not math.isfinite(p) for p in p_values):
        raise ValueError("p_values: every p-value must be a finite number")
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    steps: list[HolmStep | None] = [None] * m
    running, stop = 0.0, None
    for rank, index in enumerate(order, start=1):
        running = max(running, min(1.0, (m - rank + 1) * p_values[index]))
        if stop is None and p_values[index] >= alpha / (m - rank + 1):
            stop = rank
        level_rank = rank if stop is None else stop
        steps[index] = HolmStep(running, 1.0 - alpha / (m - level_rank + 1))
    return [step for step in steps if step is not None]


@dataclass(frozen=True)
class ShareCaptured:
    """(rule - learner) / (rule - bound): the share of the bound's headroom a learner takes,
    with the central ``confidence`` percentile interval of a bootstrap of the ratio. NaN where
    the headroom is not positive (no room to capture)."""

    share: float
    low: float
    high: float
    n_seeds: int
    n_starts: int
    confidence: float = CONFIDENCE


def share_bootstrap(
    costs: np.ndarray,
    rule: np.ndarray,
    bound: np.ndarray,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
    confidence: float = CONFIDENCE,
) -> ShareCaptured:
    """The share of headroom ``costs`` (seeds x starts) captures between ``rule`` and ``bound``
    (one cost per start each, paired by start). Each resample draws seeds, then starts, with
    replacement (as ``bootstrap_means``) and takes the ratio of the two mean differences over
    the drawn starts; resamples whose drawn headroom is not positive are left out of the
    interval (the ratio has no meaning there)."""
    costs = np.asarray(costs, dtype=float)
    rule = np.asarray(rule, dtype=float)
    bound = np.asarray(bound, dtype=float)
    if costs.ndim != 2 or costs.shape[0] == 0 or costs.shape[1] == 0:
        raise ValueError("costs: need a (seeds, starts) array with at least one of each")
    if rule.shape != (costs.shape[1],) or bound.shape != rule.shape:
        raise ValueError("rule, bound: one cost per start of costs")
    n_seeds, n_starts = costs.shape
    headroom = float(np.mean(rule - bound))
    gained = float(np.mean(rule - costs.mean(axis=0)))
    share = gained / headroom if headroom > 0.0 else float("nan")
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, n_seeds, size=(resamples, n_seeds))
    starts = rng.integers(0, n_starts, size=(resamples, n_starts))
    per_start = np.take_along_axis(costs[seeds].mean(axis=1), starts, axis=1)
    gains = (rule[starts] - per_start).mean(axis=1)
    rooms = (rule[starts] - bound[starts]).mean(axis=1)
    valid = rooms > 0.0
    if not valid.any() or not math.isfinite(share):
        return ShareCaptured(share, float("nan"), float("nan"), n_seeds, n_starts, confidence)
    ratios = gains[valid] / rooms[valid]
    tail = 100.0 * (1.0 - confidence) / 2.0
    low, high = np.percentile(ratios, [tail, 100.0 - tail])
    return ShareCaptured(share, float(low), float(high), n_seeds, n_starts, confidence)

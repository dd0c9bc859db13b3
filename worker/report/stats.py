"""DOC statistics"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import pandas as pd

from worker.sink import (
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
    """Mean over starts of (learner's mean over seeds - baseline) and its bootstrap interval."""

    mean: float
    low: float
    high: float
    n_seeds: int
    n_starts: int

    @property
    def excludes_zero(self) -> bool:
        return self.high < 0.0 or self.low > 0.0


def paired_bootstrap(
    costs: np.ndarray,
    baseline: np.ndarray,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> PairedDifference:
    """d_i = mean_s costs[s, i] - baseline[i]; mean d and a two-level bootstrap interval.

    Each resample draws seeds with replacement, then starts with replacement, and takes the
    mean paired difference over the drawn starts of the drawn seeds' mean; the interval is the
    central ``CONFIDENCE`` percentile interval of the resampled means. A fresh generator seeded
    with ``seed`` makes every interval reproducible and independent of the others.
    """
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
    tail = 100.0 * (1.0 - CONFIDENCE) / 2.0
    low, high = np.percentile(drawn.mean(axis=1), [tail, 100.0 - tail])
    mean = float((costs.mean(axis=0) - baseline).mean())
    return PairedDifference(mean, float(low), float(high), n_seeds, n_starts)

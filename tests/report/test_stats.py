"""The report's pure statistics (worker.report.stats) on numbers known in advance."""

import math

import numpy as np
import pandas as pd
import pytest

from worker.report import stats


def test_summarize_mean_sample_std_median_and_quartiles() -> None:
    spread = stats.summarize([4.0, 1.0, 3.0, 2.0])
    assert (spread.n, spread.mean, spread.median, spread.q25, spread.q75) == (
        4,
        2.5,
        2.5,
        1.75,
        3.25,
    )
    assert spread.std == pytest.approx(math.sqrt(5 / 3))
    assert math.isnan(stats.summarize([1.0]).std)
    assert stats.summarize([]).n == 0


def test_outcome_counts_and_unknown_outcome() -> None:
    outcomes = ["ok", "left_band", "ok", "off_path", "ok"]
    assert stats.outcome_counts(outcomes) == (3, 1, 1)
    with pytest.raises(ValueError, match="diverged"):
        stats.outcome_counts(["ok", "diverged"])


def test_choose_by_validation_ignores_missing_costs() -> None:
    assert stats.choose_by_validation({"a": 0.3, "b": 0.1, "c": math.nan}) == "b"
    assert stats.choose_by_validation({"b": 0.2, "a": 0.2}) == "a"  # ties: first in order
    assert stats.choose_by_validation({"a": math.nan}) is None
    assert stats.choose_by_validation({}) is None


def test_paired_costs_align_starts_by_index() -> None:
    learner = pd.DataFrame(
        {"run_id": [2, 1, 1, 2, 1, 2], "index": [1, 0, 1, 0, 2, 2], "cost": [4, 1, 2, 3, 5, 6]}
    )
    baseline = pd.DataFrame({"index": [1, 0], "cost": [0.5, 0.25]})  # start 2 not scored
    costs, reference = stats.paired_costs(learner, baseline)
    np.testing.assert_array_equal(costs, [[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(reference, [0.25, 0.5])


def test_paired_bootstrap_constant_difference_is_exact() -> None:
    costs = np.array([[1.1, 2.1, 3.1], [1.1, 2.1, 3.1]])
    d = stats.paired_bootstrap(costs, np.array([1.0, 2.0, 3.0]))
    assert (d.n_seeds, d.n_starts) == (2, 3)
    assert d.mean == pytest.approx(0.1)
    assert d.low == pytest.approx(0.1) and d.high == pytest.approx(0.1)
    assert d.excludes_zero


def test_paired_bootstrap_resamples_seeds_too() -> None:
    # Seeds differ, starts do not: a bootstrap over starts alone would give a zero-width
    # interval. Resampled seeds give means 0, 0.5 or 1 (1/4, 1/2, 1/4): the interval is [0, 1].
    costs = np.array([[0.0] * 10, [1.0] * 10])
    d = stats.paired_bootstrap(costs, np.zeros(10))
    assert d.mean == pytest.approx(0.5)
    assert (d.low, d.high) == (0.0, 1.0)
    assert not d.excludes_zero


def test_paired_bootstrap_sign_and_reproducibility() -> None:
    rng = np.random.default_rng(1)
    baseline = rng.uniform(0.1, 0.2, 30)
    cheaper = baseline - 0.05 + rng.normal(0, 0.01, (3, 30))  # every seed clearly cheaper
    d = stats.paired_bootstrap(cheaper, baseline)
    assert d.high < 0 and d.excludes_zero
    assert stats.paired_bootstrap(cheaper, baseline) == d  # fixed generator seed
    noise = baseline + np.array([[0.05, -0.05] * 15])
    assert not stats.paired_bootstrap(noise, baseline).excludes_zero
    with pytest.raises(ValueError):
        stats.paired_bootstrap(np.zeros((0, 3)), np.zeros(3))
    with pytest.raises(ValueError):
        stats.paired_bootstrap(np.zeros((2, 3)), np.zeros(2))


def test_verdict_words_from_the_interval() -> None:
    assert stats.verdict_word(-0.3, -0.1) == stats.BEATS  # upper end below 0
    assert stats.verdict_word(-0.1, 0.2) == stats.TIES  # contains 0
    assert stats.verdict_word(0.0, 0.0) == stats.TIES  # identical episodes
    assert stats.verdict_word(0.1, 0.3) == stats.LOSES  # lower end above 0
    assert stats.PairedDifference(-0.2, -0.3, -0.1, 5, 50).word == "beats"


def test_identical_costs_tie_exactly() -> None:
    # a mean over seeds of equal floats may round off them; the difference is still 0
    costs = np.full((5, 50), 0.1) + np.array([[0.0], [0.0], [0.0], [0.0], [0.0]])
    d = stats.paired_bootstrap(costs, np.full(50, 0.1))
    assert (d.mean, d.low, d.high, d.p_value, d.word) == (0.0, 0.0, 0.0, 1.0, "ties")


def test_bootstrap_p_value_and_level() -> None:
    rng = np.random.default_rng(3)
    baseline = rng.uniform(0.1, 0.2, 40)
    costs = baseline + 0.004 + rng.normal(0, 0.01, (3, 40))
    d = stats.paired_bootstrap(costs, baseline)
    wide = stats.paired_bootstrap(costs, baseline, confidence=0.999)
    assert wide.mean == d.mean and wide.p_value == d.p_value  # the same resamples
    assert wide.low < d.low and wide.high > d.high and wide.confidence == 0.999
    # the interval at level 1 - a excludes 0 exactly when the p-value is below a
    for a in (0.2, 0.1, 0.05, 0.01, 0.001):
        at = stats.paired_bootstrap(costs, baseline, confidence=1 - a)
        assert at.excludes_zero == (d.p_value < a), (a, d.p_value, at)
    with pytest.raises(ValueError, match="confidence"):
        stats.paired_bootstrap(costs, baseline, confidence=1.0)


def test_holm_adjusts_step_down() -> None:
    steps = stats.holm([0.01, 0.04, 0.03])
    # sorted 0.01, 0.03, 0.04 tested at 0.05/3, 0.05/2, 0.05: the second fails, so Holm stops
    assert [s.adjusted_p for s in steps] == pytest.approx([0.03, 0.06, 0.06])
    assert [s.confidence for s in steps] == pytest.approx(
        [1 - 0.05 / 3, 1 - 0.05 / 2, 1 - 0.05 / 2]
    )
    # every claim holds: each is tested at its own rank's level
    steps = stats.holm([0.001, 0.02, 0.012])
    assert [s.adjusted_p for s in steps] == pytest.approx([0.003, 0.024, 0.024])
    assert [s.confidence for s in steps] == pytest.approx([1 - 0.05 / 3, 1 - 0.05, 1 - 0.05 / 2])
    assert stats.holm([0.6]) == [stats.HolmStep(0.6, 0.95)]  # one claim: no adjustment
    assert [s.adjusted_p for s in stats.holm([0.5, 0.7])] == [1.0, 1.0]  # capped at 1
    assert stats.holm([]) == []
    with pytest.raises(ValueError, match="p_values"):
        stats.holm([0.1, math.nan])


def test_holm_adjusted_intervals_agree_with_adjusted_p_values() -> None:
    rng = np.random.default_rng(7)
    baseline = rng.uniform(0.1, 0.2, 30)
    pairs = [
        (baseline + shift + rng.normal(0, 0.02, (3, 30)), baseline)
        for shift in (0.0, 0.006, 0.01, 0.03, -0.02)
    ]
    differences = [stats.paired_bootstrap(*pair) for pair in pairs]
    steps = stats.holm([d.p_value for d in differences])
    for pair, step in zip(pairs, steps, strict=True):
        adjusted = stats.paired_bootstrap(*pair, confidence=step.confidence)
        assert adjusted.excludes_zero == (step.adjusted_p < 0.05)
        assert step.confidence >= 0.95


def test_share_bootstrap_ratio_of_paired_gains() -> None:
    rule = np.array([1.0, 2.0, 3.0, 4.0])
    bound = rule - 0.2  # headroom 0.2 on every start
    learner = np.vstack([rule - 0.1, rule - 0.1])  # takes 0.1 of it: half
    found = stats.share_bootstrap(learner, rule, bound, resamples=200)
    assert (found.share, found.low, found.high) == pytest.approx((0.5, 0.5, 0.5))
    assert (found.n_seeds, found.n_starts) == (2, 4)
    # worse than the rule: a negative share; no headroom: no share at all
    assert stats.share_bootstrap(learner + 0.3, rule, bound, resamples=50).share == pytest.approx(
        -1.0
    )
    none = stats.share_bootstrap(learner, rule, rule + 0.1, resamples=50)
    assert math.isnan(none.share) and math.isnan(none.low)
    with pytest.raises(ValueError, match="rule, bound"):
        stats.share_bootstrap(learner, rule, bound[:2])

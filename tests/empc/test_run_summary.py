"""The run summary: means and spreads over the final evaluation's episodes."""

from __future__ import annotations

import math

import numpy as np

from worker.config import RunConfig
from worker.sink import REQUIRED_SUMMARY_KEYS, SPREAD_KEYS, MemorySink, summarize_episodes
from worker.training import train


def test_baseline_summary_spread_is_the_std_over_its_evaluation_episodes() -> None:
    config = RunConfig(algorithm="periodic", rho_c=0.01, eval_random_episodes=4)
    sink = MemorySink()
    summary = train(config, sink).summary
    assert set(summary) == set(REQUIRED_SUMMARY_KEYS)
    assert len(sink.evaluations) == 5  # 1 deterministic + 4 randomised starts
    costs = [e.cost for e in sink.evaluations]
    assert math.isclose(summary["cost"], float(np.mean(costs)), rel_tol=1e-12)
    assert math.isclose(summary["cost_std"], float(np.std(costs)), rel_tol=1e-12)
    # randomised starts really differ, so the spread is not zero
    assert summary["cost_std"] > 0
    assert math.isclose(summary["A_f_std"], float(np.std([e.A_f for e in sink.evaluations])))


def test_single_episode_has_zero_spread_and_no_episode_gives_zeros() -> None:
    summary = train(RunConfig(algorithm="always"), MemorySink()).summary
    assert all(summary[key] == 0.0 for key in SPREAD_KEYS)
    empty = summarize_episodes([])
    assert set(empty) == set(REQUIRED_SUMMARY_KEYS) - {"wall_time_s"}
    assert all(value == 0.0 for value in empty.values())

"""The run summary: means and spreads over the final evaluation's episodes."""

from __future__ import annotations

import math

import numpy as np

from worker.config import RunConfig
from worker.config.sink import (
    REQUIRED_SUMMARY_KEYS,
    SPREAD_KEYS,
    EvaluationRecord,
    MemorySink,
    summarize_episodes,
)
from worker.empc.evaluation import EpisodeEvaluation
from worker.runner.training import train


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
    sink = MemorySink()
    summary = train(RunConfig(algorithm="always"), sink).summary
    assert all(summary[key] == 0.0 for key in SPREAD_KEYS)
    # The one x0 episode is reported as an evaluation carrying its metrics and trace.
    (record,) = sink.evaluations
    assert (record.episode, record.eval_return, record.cost) == (
        0,
        summary["return"],
        summary["cost"],
    )
    assert record.mpc_solves == summary["mpc_solves"] and isinstance(record.mpc_solves, int)
    assert record.trace is not None and record.validation_cost is None
    empty = summarize_episodes([])
    assert set(empty) == set(REQUIRED_SUMMARY_KEYS) - {"wall_time_s"}
    assert all(value == 0.0 for value in empty.values())


def _episode(**changes: object) -> EpisodeEvaluation:
    values: dict = {
        "return_": -0.25,
        "cost": 0.25,
        "A_f": 0.4,
        "E_mpc": 0.06,
        "mpc_solves": 40,
        "mpc_time_s": 0.5,
        "solver_failures": 0,
        "length": 100,
        "terminated": False,
        "trace": {"t": np.array([0.2, 0.4])},
    }
    values.update(changes)
    return EpisodeEvaluation(**values)


def test_an_evaluation_record_of_an_episode_carries_its_metrics() -> None:
    one = _episode()
    record = EvaluationRecord.of(one, episode=3, env_step=400, trace=one.trace, validation_cost=0.3)
    assert record == EvaluationRecord(
        episode=3,
        env_step=400,
        eval_return=-0.25,
        cost=0.25,
        A_f=0.4,
        E_mpc=0.06,
        mpc_solves=40,
        mpc_time_s=0.5,
        trace=one.trace,
        validation_cost=0.3,
    )
    bare = EvaluationRecord.of(one, episode=0, env_step=1)
    assert bare.trace is None and bare.validation_cost is None


def test_an_evaluation_record_of_a_summary_rounds_the_mean_solves() -> None:
    summary = {
        "return": -0.5,
        "cost": 0.5,
        "A_f": 0.3,
        "E_mpc": 0.07,
        "mpc_solves": 36.6,
        "mpc_time_s": 0.2,
        "validation_cost": 0.45,
    }
    record = EvaluationRecord.of(summary, episode=9, env_step=1000)
    assert (record.eval_return, record.cost, record.A_f, record.E_mpc) == (-0.5, 0.5, 0.3, 0.07)
    assert record.mpc_solves == 37 and isinstance(record.mpc_solves, int)
    assert record.mpc_time_s == 0.2
    assert record.validation_cost is None  # only when asked for: the caller decides

"""Smoke test of the public path the rest of the project uses: train() on a baseline config."""

from __future__ import annotations

import math

from worker.config import RunConfig
from worker.config.sink import REQUIRED_SUMMARY_KEYS, TRACE_FIELDS, MemorySink
from worker.runner.training import train


def test_baseline_run_through_train_reports_finite_metrics() -> None:
    config = RunConfig(algorithm="periodic", hyperparameters={"period_steps": 4}, rho_c=0.01)
    sink = MemorySink()
    result = train(config, sink)
    assert set(REQUIRED_SUMMARY_KEYS) <= set(result.summary)
    assert all(math.isfinite(value) for value in result.summary.values())
    assert result.summary["A_f"] == 0.25  # steps 0, 4, ..., 96 of 100
    assert result.summary["mpc_solves"] == 25
    evaluation = sink.evaluations[0]
    assert evaluation.trace is not None and set(evaluation.trace) == set(TRACE_FIELDS)
    assert len(evaluation.trace["t"]) == 100
    assert math.isclose(evaluation.cost, evaluation.E_mpc + 0.01 * 25, rel_tol=1e-9)

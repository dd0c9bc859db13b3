"""``tradeoff``: a rho_c sweep of one learned configuration beside the calibrated baselines."""

from __future__ import annotations

from typing import Any

from worker.config import RunConfig
from worker.config.grids.extended import EXTENDED_RHO_C
from worker.config.grids.planning import (
    DEFAULT_GRID_SEEDS,
    LEARNER_TAG,
    Grid,
    GridRequest,
    PlannedRun,
    calibrated_baselines,
    check_budget_and_seeds,
    grid_evaluation,
    learner_budget,
)
from worker.config.grids.robust import ROBUST_RHO_C
from worker.config.methods import run_name

TRADEOFF_TAG = "tradeoff"  # tag of every run of a trade-off grid
# The rho_c values of the curve at and above 0.001 (the extended grid's half-decade steps) that
# the robust grid does not already train: together with its two they make the curve.
TRADEOFF_RHO_C: tuple[float, ...] = tuple(
    r for r in EXTENDED_RHO_C if r >= min(ROBUST_RHO_C) and r not in ROBUST_RHO_C
)


def tradeoff_runs(
    config: RunConfig, budget: str = "paper", seeds: int = DEFAULT_GRID_SEEDS
) -> list[PlannedRun]:
    """A rho_c sweep of one configuration (e.g. ``docs/results/best_trigger_rho_0.01.json``):
    ``config`` at every ``TRADEOFF_RHO_C`` x seeds, beside the calibrated baselines there.

    The configuration keeps everything but ``rho_c`` and ``seed`` (and, with the short budget,
    its training length and the number of evaluation starts). Its points at the robust grid's
    rho_c are that grid's runs (same names), so the report reads both sweeps for the whole curve.
    """
    check_budget_and_seeds(budget, seeds)
    if not config.is_learned:
        raise ValueError("config: a trade-off sweep is of a learned configuration")
    if config.reevaluation is not None:
        raise ValueError("config.reevaluation: give a training configuration")
    planned: list[PlannedRun] = []
    for rho_c in TRADEOFF_RHO_C:
        planned.extend(calibrated_baselines(rho_c, TRADEOFF_TAG, budget))
    hyper, steps = learner_budget(config.algorithm, budget)
    fields = config.model_dump(mode="json")
    if budget == "short":
        fields["hyperparameters"] = {**fields["hyperparameters"], **hyper}
        fields["total_steps"] = steps
        short = grid_evaluation(budget)
        fields["evaluation"] = {
            **fields["evaluation"],
            "validation_starts": short.validation_starts,
            "test_starts": short.test_starts,
        }
    for seed in range(seeds):
        for rho_c in TRADEOFF_RHO_C:
            run = RunConfig.model_validate({**fields, "rho_c": rho_c, "seed": seed})
            planned.append(
                PlannedRun(name=run_name(run), config=run, tags=(TRADEOFF_TAG, LEARNER_TAG))
            )
    return planned


def _describe_tradeoff(request: GridRequest) -> dict[str, Any]:
    assert request.config is not None  # Grid.checked
    return {
        "kind": "tradeoff",
        "budget": request.budget,
        "seeds": request.seeds,
        "rho_c": list(TRADEOFF_RHO_C),
        "config": request.config.model_dump(mode="json"),
        "other_points": "the robust grid's runs of this configuration at "
        + ", ".join(f"{r:g}" for r in ROBUST_RHO_C),
    }


def _plan_tradeoff(request: GridRequest) -> list[PlannedRun]:
    assert request.config is not None  # Grid.checked
    return tradeoff_runs(request.config, request.budget, request.seeds)


GRID = Grid(
    "tradeoff",
    "trade-off grid",
    "one configuration (--config, e.g. docs/results/best_trigger_rho_0.01.json) at "
    "rho_c {" + ", ".join(f"{r:g}" for r in TRADEOFF_RHO_C) + "} with the calibrated "
    "baselines: with the robust grid's points, its A_f vs E_mpc curve",
    _plan_tradeoff,
    _describe_tradeoff,
    needs_config=True,
)

"""``table1``: the paper's Table I (learners x rho_c x seeds, calibrated baselines), every run
also evaluated on validation and test starts."""

from __future__ import annotations

from typing import Any

from worker.config.grids.planning import (
    DEFAULT_GRID_SEEDS,
    LEARNER_TAG,
    TABLE_ONE_TAG,
    Grid,
    GridRequest,
    PlannedRun,
    baselines_and_learners,
    describe_learner_grid,
)

TABLE_ONE_RHO_C: tuple[float, ...] = (0.0, 0.001, 0.01)


def table_one_runs(budget: str = "paper", seeds: int = DEFAULT_GRID_SEEDS) -> list[PlannedRun]:
    """The runs that reproduce Table I: learners x rho_c x seeds, calibrated baselines.

    ``budget="paper"`` uses each algorithm's paper budget (50,000 steps off-policy, 100,000 on
    PPO); ``"short"`` a smoke budget. Deterministic baselines get one seed. Every run is
    evaluated on x0 (the paper's protocol), 20 validation and 50 test starts (the robust
    protocol), so one grid feeds both sections of the report. Names are stable, so re-planning
    the same grid finds the runs that already exist.
    """
    # Seed-major, longest learners first within a seed: the order of creation, and the claim
    # order too (``planned_priority``: seed rounds, longest first within a round), so a grid
    # stopped part-way has every cell at the same number of seeds.
    return baselines_and_learners(TABLE_ONE_RHO_C, budget, seeds, TABLE_ONE_TAG, (LEARNER_TAG,))


def _describe_table_one(request: GridRequest) -> dict[str, Any]:
    return describe_learner_grid("table-i", request, TABLE_ONE_RHO_C)


GRID = Grid(
    "table1",
    "Table I",
    "the paper's Table I: learners x rho_c {0, 0.001, 0.01}, calibrated baselines",
    lambda request: table_one_runs(request.budget, request.seeds),
    _describe_table_one,
)

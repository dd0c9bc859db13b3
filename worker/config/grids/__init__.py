"""Grid planners: the named grids ``empc reproduce --grid`` and ``POST /api/reproduce`` queue.

A grid is a list of ``PlannedRun`` (a name unique within the grid, a ``RunConfig``, tags). Names
are stable (``worker.config.methods.run_name``), so planning the same grid again finds the runs
that exist and the sweep resumes (``db.sweeps.ensure_sweep``). ``GRIDS`` is the registry: each
``Grid`` has its planner, its sweep name and the description stored with the sweep. To add a
grid, write its module (its planner and its ``GRID``) and add it to the registry line below
(``docs/contributing.md``).

- ``table1``: the paper's Table I (learners x rho_c x seeds, calibrated baselines), every run
  also evaluated on validation and test starts;
- ``extended``: a rho_c sweep with the fixed schedules and a steps-since-event ablation;
- ``robust``: the safe learned-trigger arm (features observation, normalisation, guard,
  randomised training starts) against calibrated baselines under the robust protocol;
- ``tradeoff``: one configuration over the trade-off curve's rho_c;
- ``headroom``: the oracle (plant lookahead), the nominal lookahead and the imitation learner
  at every rho_c of the trade-off curve.

Shared planning (priorities, budgets, calibrated baselines): ``worker.config.grids.planning``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from worker.config import RunConfig
from worker.config.grids import extended, headroom, robust, table_one, tradeoff
from worker.config.grids.planning import (
    DEFAULT_GRID_SEEDS,
    EXTENDED_DEFAULT_LEARNERS,
    Grid,
    GridRequest,
    PlannedRun,
)

# The registry line: every grid's module, in the order the CLI and the API list them.
GRIDS: dict[str, Grid] = {
    module.GRID.name: module.GRID for module in (table_one, extended, robust, tradeoff, headroom)
}
GRID_NAMES: tuple[str, ...] = tuple(GRIDS)
# The grids POST /api/reproduce plans (a grid of one configuration is planned by the CLI).
API_GRID_NAMES: tuple[str, ...] = tuple(
    name for name, grid in GRIDS.items() if not grid.needs_config
)


def get_grid(name: str) -> Grid:
    if name not in GRIDS:
        raise ValueError(f"grid: must be one of {', '.join(GRID_NAMES)}")
    return GRIDS[name]


@dataclass(frozen=True)
class PlannedSweep:
    """What planning a named grid gives: the sweep's name (its resume key), the description
    stored with it and its runs. ``empc reproduce`` and ``POST /api/reproduce`` both plan
    through ``plan_sweep`` and hand the result to ``db.sweeps.ensure_sweep``."""

    name: str
    description: dict[str, Any]
    runs: list[PlannedRun]


def plan_sweep(
    grid: str,
    budget: str = "paper",
    seeds: int = DEFAULT_GRID_SEEDS,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
    config: RunConfig | None = None,
) -> PlannedSweep:
    """The named grid's sweep: name, description and planned runs."""
    chosen = get_grid(grid)
    request = chosen.checked(GridRequest(budget, seeds, learners, config))
    return PlannedSweep(chosen.sweep_name(request), chosen.describe(request), chosen.plan(request))


RERUN_LABEL_MAX_CHARS = 60


def check_rerun_label(label: str) -> str:
    """A ``--rerun`` label, stripped; ValueError when it is blank, too long or has control
    characters (it becomes part of the sweep's name)."""
    text = label.strip()
    if not text:
        raise ValueError("give a non-empty label")
    if len(text) > RERUN_LABEL_MAX_CHARS:
        raise ValueError(f"at most {RERUN_LABEL_MAX_CHARS} characters")
    if any(not character.isprintable() for character in text):
        raise ValueError("printable characters only")
    return text


def rerun_sweep(planned: PlannedSweep, label: str | None) -> PlannedSweep:
    """The grid planned again from scratch in a sweep of its own (``label``; None: the grid's
    own sweep): the same runs under the same names, the sweep named after the grid's sweep and
    the label, which the description keeps as ``rerun``. Planning it again with the same label
    resumes it, as the grid's own sweep resumes."""
    if label is None:
        return planned
    return PlannedSweep(
        f"{planned.name}, rerun {label}", {**planned.description, "rerun": label}, planned.runs
    )


def grid_runs(
    grid: str,
    budget: str = "paper",
    seeds: int = 3,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
    config: RunConfig | None = None,
) -> list[PlannedRun]:
    """The planned runs of the named grid (``GRIDS``)."""
    return plan_sweep(grid, budget, seeds, learners, config).runs


def reproduce_sweep_name(
    grid: str,
    budget: str,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
    config: RunConfig | None = None,
) -> str:
    """The sweep name of the named grid (``Grid.sweep_name``)."""
    chosen = get_grid(grid)
    return chosen.sweep_name(chosen.checked(GridRequest(budget, 1, learners, config)))


def reproduce_grid_description(
    grid: str,
    budget: str,
    seeds: int,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
    config: RunConfig | None = None,
) -> dict[str, Any]:
    """The sweep's stored ``grid`` JSON: what was planned, for people reading the sweep."""
    chosen = get_grid(grid)
    return chosen.describe(chosen.checked(GridRequest(budget, seeds, learners, config)))

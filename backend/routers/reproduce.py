"""``/api/reproduce``: queue (or resume) a named grid (``worker.config.grids.GRIDS``) as a sweep.

The same sweep as ``empc reproduce [--grid ...]``: planned by ``worker.config.grids.plan_sweep``
and ``db.sweeps.ensure_sweep`` (the dry run too) under the same name, so the CLI and the
dashboard resume each other's grid instead of starting a second one.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Literal

from fastapi import APIRouter, Query, Response
from pydantic import BaseModel, ConfigDict, Field, field_validator

from backend.dependencies import TOKEN_REQUIRED, EngineDep, SettingsDep
from backend.errors import OverLimit
from backend.responses import sweep_out
from backend.run_models import strict_body
from backend.schemas import SweepOut, error_responses
from backend.values import LEARNED_ALGORITHMS, LearnedAlgorithmName, unique_list
from db import queries
from db.engine import read_session
from db.sweeps import cells_of, ensure_sweep
from worker.config.grids import (
    API_GRID_NAMES,
    GRIDS,
    RERUN_LABEL_MAX_CHARS,
    check_rerun_label,
    plan_sweep,
    rerun_sweep,
)
from worker.config.grids.planning import (
    BUDGETS,
    DEFAULT_GRID_SEEDS,
    EXTENDED_DEFAULT_LEARNERS,
    MAX_GRID_SEEDS,
    GridRequest,
)

router = APIRouter(tags=["sweeps"])

GridName = Literal.__getitem__(API_GRID_NAMES)
BudgetName = Literal.__getitem__(BUDGETS)
GRID_HELP = "; ".join(f"{name}: {GRIDS[name].summary}" for name in API_GRID_NAMES)
LEARNER_GRIDS = ", ".join(name for name in API_GRID_NAMES if GRIDS[name].uses_learners)


class ReproduceRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    budget: BudgetName = Field(  # type: ignore[valid-type]
        "paper", description="paper: the paper's training budgets; short: a smoke version."
    )
    seeds: int = Field(
        DEFAULT_GRID_SEEDS, ge=1, le=MAX_GRID_SEEDS, description="Seeds per learner and rho_c."
    )
    grid: GridName = Field(  # type: ignore[valid-type]
        "table1",
        description=GRID_HELP,
    )
    learners: unique_list(LearnedAlgorithmName, min_length=1) = Field(  # type: ignore[valid-type]
        default_factory=lambda: list(EXTENDED_DEFAULT_LEARNERS),
        description=f"Learners of the grid (used by {LEARNER_GRIDS}; the other grids plan every "
        "learner).",
    )

    rerun: str | None = Field(
        None,
        min_length=1,
        max_length=RERUN_LABEL_MAX_CHARS,
        description="Plan the grid again from scratch in a sweep of its own, named after the "
        "grid's sweep and this label (`empc reproduce --rerun LABEL`; the same label resumes "
        "it); null: the grid's own sweep.",
    )

    @field_validator("rerun")
    @classmethod
    def _rerun_label(cls, value: str | None) -> str | None:
        return None if value is None else check_rerun_label(value)

    @field_validator("learners", mode="before")
    @classmethod
    def _learned_only(cls, value: object) -> object:
        for name in value if isinstance(value, list) else []:
            if isinstance(name, str) and name not in LEARNED_ALGORITHMS:
                raise ValueError(
                    f"{name!r} is not a learned algorithm; learned: {', '.join(LEARNED_ALGORITHMS)}"
                )
        return value


if TYPE_CHECKING:
    ReproduceBody = ReproduceRequest
else:
    ReproduceBody = strict_body(ReproduceRequest)


class ReproduceOut(BaseModel):
    sweep: SweepOut
    created: list[int]
    requeued: list[int]
    kept: list[int]


class ReproducePreview(BaseModel):
    """What a submit would do, counted without writing anything (``?dry_run=true``)."""

    dry_run: Literal[True] = True
    name: str = Field(description="The sweep's name (the one `empc reproduce` uses).")
    sweep_id: int | None = Field(description="The existing sweep of that name, or null.")
    planned: int = Field(description="Runs in the grid: new + requeued + kept.")
    new: int = Field(description="Runs the sweep lacks; a submit creates them.")
    requeued: int = Field(description="Failed or cancelled runs; a submit queues them again.")
    kept: int = Field(description="Queued, running or succeeded runs; a submit leaves them.")


@router.post(
    "/api/reproduce",
    status_code=201,
    dependencies=TOKEN_REQUIRED,
    response_model=ReproduceOut | ReproducePreview,
    responses={
        200: {
            "description": "The sweep existed (missing or failed runs were queued), or the "
            "dry run's counts."
        },
        **error_responses(403),
    },
)
def reproduce(
    engine: EngineDep,
    settings: SettingsDep,
    response: Response,
    request: ReproduceBody | None = None,
    dry_run: Annotated[bool, Query(description="Only count what a submit would do.")] = False,
) -> ReproduceOut | ReproducePreview:
    request = request or ReproduceRequest()
    learners = tuple(request.learners)
    planned = rerun_sweep(
        plan_sweep(request.grid, request.budget, request.seeds, learners), request.rerun
    )
    name, grid, cells = planned.name, planned.description, cells_of(planned.runs)
    if not dry_run and len(cells) > settings.max_sweep_runs:
        # The same limit as POST /api/sweeps: one request queues at most this many runs.
        raise OverLimit(
            f"the grid plans {len(cells)} runs; this server takes at most "
            f"{settings.max_sweep_runs} from one request (EMPC_MAX_SWEEP_RUNS); "
            "`empc reproduce` has no such limit"
        )
    if dry_run:
        response.status_code = 200
        preview = ensure_sweep(engine, name, grid, cells, dry_run=True)
        return ReproducePreview(
            name=name,
            sweep_id=preview.sweep_id,
            planned=preview.planned,
            new=len(preview.new),
            requeued=len(preview.requeued),
            kept=len(preview.kept),
        )
    plan = ensure_sweep(engine, name, grid, cells)
    if not plan.created:
        response.status_code = 200
    with read_session(engine) as session:
        sweep = sweep_out(session, queries.get_sweep(session, plan.sweep_id))
    return ReproduceOut(sweep=sweep, created=plan.created, requeued=plan.requeued, kept=plan.kept)


class GridOut(BaseModel):
    """A named grid of ``worker.config.grids.GRIDS``: what the dashboard's panel offers."""

    name: GridName = Field(description="The grid's name (`empc reproduce --grid NAME`).")  # type: ignore[valid-type]
    title: str = Field(description="Display title; the sweep is named after it.")
    summary: str = Field(description="What the grid plans.")
    sweep_name: str = Field(description="The sweep's name with the paper budget.")
    uses_learners: bool = Field(description="The grid takes a learner choice (`learners`).")
    default_seeds: int = Field(description="Seeds per learner cell when none are given.")


@router.get("/api/grids", response_model=list[GridOut])
def list_grids() -> list[GridOut]:
    """Every grid ``POST /api/reproduce`` plans, in the registry's order (a grid of one
    configuration, such as ``tradeoff``, is planned with ``empc reproduce --config``)."""
    return [
        GridOut(
            name=grid.name,
            title=grid.title,
            summary=grid.summary,
            sweep_name=grid.sweep_name(GridRequest(budget="paper")),
            uses_learners=grid.uses_learners,
            default_seeds=DEFAULT_GRID_SEEDS,
        )
        for grid in (GRIDS[name] for name in API_GRID_NAMES)
    ]

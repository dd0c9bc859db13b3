"""``/api/reproduce``: queue (or resume) the paper's Table I grid, or the extended grid, as a sweep.

The same sweep as ``empc reproduce [--grid ...]``: planned by ``worker.config.grid_runs`` and
stored with ``db.sweeps.ensure_sweep`` under the same name (``worker.config.reproduce_sweep_name``),
so the CLI and the dashboard resume each other's grid instead of starting a second one.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Query, Response
from pydantic import BaseModel, ConfigDict, Field, field_validator
from sqlalchemy import Engine, select

from backend.dependencies import TOKEN_REQUIRED, EngineDep
from backend.schemas import SweepOut
from backend.store import get_sweep, sweep_out
from db.engine import read_session
from db.models import Run, RunStatus, Sweep
from db.sweeps import PlannedCell, ensure_sweep
from worker.config import (
    DEFAULT_GRID_SEEDS,
    EXTENDED_DEFAULT_LEARNERS,
    grid_runs,
    reproduce_grid_description,
    reproduce_sweep_name,
)

router = APIRouter(tags=["sweeps"])


class ReproduceRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    budget: Literal["paper", "short"] = Field(
        "paper", description="paper: the paper's training budgets; short: a smoke version."
    )
    seeds: int = Field(DEFAULT_GRID_SEEDS, ge=1, le=100, description="Seeds per learner and rho_c.")
    grid: Literal["table1", "extended"] = Field(
        "table1",
        description="table1: the paper's Table I; extended: the rho_c sweep with baselines, the "
        "steps-since-event ablation and randomised-start evaluation (beyond the paper).",
    )
    learners: list[str] = Field(
        default_factory=lambda: list(EXTENDED_DEFAULT_LEARNERS),
        min_length=1,
        max_length=20,
        description="Learners of the extended grid's rho_c sweep (ignored by table1).",
    )

    @field_validator("learners")
    @classmethod
    def _known_learners(cls, value: list[str]) -> list[str]:
        # Planning a one-seed short grid checks every name (learned, no repeats) cheaply.
        try:
            grid_runs("extended", "short", 1, tuple(value))
        except ValueError as error:
            raise ValueError(str(error).removeprefix("learners: ")) from None
        return value

    def planned_learners(self) -> tuple[str, ...]:
        return tuple(self.learners) if self.grid == "extended" else EXTENDED_DEFAULT_LEARNERS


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


_RETRIED_STATUSES = (RunStatus.FAILED.value, RunStatus.CANCELLED.value)


def preview_sweep(engine: Engine, name: str, cells: list[PlannedCell]) -> ReproducePreview:
    """Classify ``cells`` the way ``ensure_sweep`` would, read-only."""
    with read_session(engine) as session:
        sweep_id = session.execute(select(Sweep.id).where(Sweep.name == name)).scalars().first()
        status_by_name: dict[str, str] = {}
        if sweep_id is not None:
            rows = session.execute(select(Run.name, Run.status).where(Run.sweep_id == sweep_id))
            status_by_name = {run_name: status for run_name, status in rows}
    statuses = [status_by_name.get(cell.name) for cell in cells]
    requeued = sum(status in _RETRIED_STATUSES for status in statuses)
    new = statuses.count(None)
    return ReproducePreview(
        name=name,
        sweep_id=sweep_id,
        planned=len(cells),
        new=new,
        requeued=requeued,
        kept=len(cells) - new - requeued,
    )


@router.post(
    "/api/reproduce",
    status_code=201,
    dependencies=TOKEN_REQUIRED,
    response_model=ReproduceOut | ReproducePreview,
    responses={
        200: {
            "description": "The sweep existed (missing or failed runs were queued), or the "
            "dry run's counts."
        }
    },
)
def reproduce(
    engine: EngineDep,
    response: Response,
    request: ReproduceRequest | None = None,
    dry_run: bool = Query(False, description="Only count what a submit would do."),
) -> ReproduceOut | ReproducePreview:
    request = request or ReproduceRequest()
    learners = request.planned_learners()
    name = reproduce_sweep_name(request.grid, request.budget, learners)
    cells = [
        PlannedCell(
            name=planned.name, config=planned.config.model_dump(mode="json"), tags=planned.tags
        )
        for planned in grid_runs(request.grid, request.budget, request.seeds, learners)
    ]
    if dry_run:
        response.status_code = 200
        return preview_sweep(engine, name, cells)
    grid = reproduce_grid_description(request.grid, request.budget, request.seeds, learners)
    plan = ensure_sweep(engine, name, grid, cells)
    if not plan.created:
        response.status_code = 200
    with read_session(engine) as session:
        sweep = sweep_out(session, get_sweep(session, plan.sweep_id))
    return ReproduceOut(sweep=sweep, created=plan.created, requeued=plan.requeued, kept=plan.kept)

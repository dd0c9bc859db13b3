"""``/api/reproduce``: queue (or resume) the paper's Table I grid as one sweep.

The same sweep as ``empc reproduce``: planned by ``worker.config.table_one_runs`` and stored with
``db.sweeps.ensure_sweep`` under the same name, so the CLI and the dashboard resume each other's
grid instead of starting a second one.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Query, Response
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import Engine, select

from backend.dependencies import TOKEN_REQUIRED, EngineDep
from backend.schemas import SweepOut
from backend.store import get_sweep, sweep_out
from db.engine import read_session
from db.models import Run, RunStatus, Sweep
from db.sweeps import PlannedCell, ensure_sweep
from worker.config import TABLE_ONE_LEARNERS, TABLE_ONE_RHO_C, table_one_runs

router = APIRouter(tags=["sweeps"])


class ReproduceRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    budget: Literal["paper", "short"] = Field(
        "paper", description="paper: the paper's training budgets; short: a smoke version."
    )
    seeds: int = Field(3, ge=1, le=100, description="Seeds per learner and rho_c.")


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


def table_one_sweep_name(budget: str, seeds: int) -> str:
    """Must equal ``worker.reproduce.sweep_name`` (a test checks it)."""
    return f"Reproduce Table I ({budget} budget, {seeds} seed{'s' if seeds != 1 else ''})"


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
    name = table_one_sweep_name(request.budget, request.seeds)
    cells = [
        PlannedCell(
            name=planned.name, config=planned.config.model_dump(mode="json"), tags=planned.tags
        )
        for planned in table_one_runs(request.budget, request.seeds)
    ]
    if dry_run:
        response.status_code = 200
        return preview_sweep(engine, name, cells)
    grid = {
        "kind": "table-i",
        "budget": request.budget,
        "seeds": request.seeds,
        "algorithms": ["always", "periodic", "threshold", *TABLE_ONE_LEARNERS],
        "rho_c": list(TABLE_ONE_RHO_C),
    }
    plan = ensure_sweep(engine, name, grid, cells)
    if not plan.created:
        response.status_code = 200
    with read_session(engine) as session:
        sweep = sweep_out(session, get_sweep(session, plan.sweep_id))
    return ReproduceOut(sweep=sweep, created=plan.created, requeued=plan.requeued, kept=plan.kept)

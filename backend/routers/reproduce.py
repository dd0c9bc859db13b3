"""``/api/reproduce``: queue (or resume) the paper's Table I grid as one sweep.

The same sweep as ``empc reproduce``: planned by ``worker.config.table_one_runs`` and stored with
``db.sweeps.ensure_sweep`` under the same name, so the CLI and the dashboard resume each other's
grid instead of starting a second one.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Response
from pydantic import BaseModel, ConfigDict, Field

from backend.dependencies import TOKEN_REQUIRED, EngineDep
from backend.schemas import SweepOut
from backend.store import get_sweep, sweep_out
from db.engine import read_session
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


def table_one_sweep_name(budget: str, seeds: int) -> str:
    """Must equal ``worker.reproduce.sweep_name`` (a test checks it)."""
    return f"Reproduce Table I ({budget} budget, {seeds} seed{'s' if seeds != 1 else ''})"


@router.post(
    "/api/reproduce",
    status_code=201,
    dependencies=TOKEN_REQUIRED,
    response_model=ReproduceOut,
    responses={200: {"description": "The sweep existed; missing or failed runs were queued."}},
)
def reproduce(
    engine: EngineDep, response: Response, request: ReproduceRequest | None = None
) -> ReproduceOut:
    request = request or ReproduceRequest()
    cells = [
        PlannedCell(
            name=planned.name, config=planned.config.model_dump(mode="json"), tags=planned.tags
        )
        for planned in table_one_runs(request.budget, request.seeds)
    ]
    grid = {
        "kind": "table-i",
        "budget": request.budget,
        "seeds": request.seeds,
        "algorithms": ["always", "periodic", "threshold", *TABLE_ONE_LEARNERS],
        "rho_c": list(TABLE_ONE_RHO_C),
    }
    plan = ensure_sweep(engine, table_one_sweep_name(request.budget, request.seeds), grid, cells)
    if not plan.created:
        response.status_code = 200
    with read_session(engine) as session:
        sweep = sweep_out(session, get_sweep(session, plan.sweep_id))
    return ReproduceOut(sweep=sweep, created=plan.created, requeued=plan.requeued, kept=plan.kept)

"""``/api/sweeps``: queue a grid of runs as one sweep; list, read, rename and delete sweeps."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from backend.dependencies import TOKEN_REQUIRED, EngineDep, SessionDep, SettingsDep, SweepId
from backend.responses import run_out, sweep_out
from backend.run_listing import DEFAULT_PAGE_SIZE, MAX_PAGE_SIZE
from backend.schemas import (
    Page,
    SweepBody,
    SweepCreated,
    SweepOut,
    SweepUpdateBody,
    error_responses,
)
from backend.submission import default_run_name, queue_refusal, sweep_configs
from backend.values import MAX_ID, NAME_MAX_CHARS
from db import queries, queue
from db.engine import read_session
from worker.config.grids.planning import planned_priority

router = APIRouter(prefix="/api/sweeps", tags=["sweeps"])


@router.post(
    "",
    status_code=201,
    dependencies=TOKEN_REQUIRED,
    response_model=SweepCreated,
    responses=error_responses(403),
)
def create_sweep(request: SweepBody, engine: EngineDep, settings: SettingsDep) -> SweepCreated:
    """Queue every (algorithm, rho_c, seed) of the grid; 403 above EMPC_MAX_SWEEP_RUNS runs."""
    configs = sweep_configs(request, settings.max_sweep_runs)
    grid = {
        "algorithms": request.algorithms,
        "rho_c": request.rho_c,
        "seeds": request.seeds,
        "base": request.base.model_dump(mode="json", exclude_unset=True),
        "hyperparameters": request.hyperparameters.model_dump(mode="json", exclude_unset=True),
    }
    try:
        sweep_id, run_ids = queue.enqueue_sweep(
            engine,
            request.name,
            grid,
            [config.model_dump(mode="json") for config in configs],
            run_names=[
                f"{request.name}: {default_run_name(config)}"[:NAME_MAX_CHARS] for config in configs
            ],
            tags=request.tags,
            priorities=[planned_priority(config) for config in configs],
        )
    except ValueError as error:
        raise queue_refusal(error) from None
    with read_session(engine) as session:
        return SweepCreated(
            sweep=sweep_out(session, queries.get_sweep(session, sweep_id)),
            runs=[run_out(run) for run in queries.get_runs(session, run_ids)],
        )


@router.get("", response_model=Page[SweepOut])
def sweeps_page(
    session: SessionDep,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE_SIZE)] = DEFAULT_PAGE_SIZE,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> Page[SweepOut]:
    sweeps, total = queries.list_sweeps(session, limit=limit, offset=offset)
    return Page[SweepOut](
        items=[sweep_out(session, sweep) for sweep in sweeps],
        total=total,
        limit=limit,
        offset=offset,
    )


@router.get("/{sweep_id}", response_model=SweepOut, responses=error_responses(404))
def read_sweep(sweep_id: SweepId, session: SessionDep) -> SweepOut:
    return sweep_out(session, queries.get_sweep(session, sweep_id))


@router.patch(
    "/{sweep_id}",
    dependencies=TOKEN_REQUIRED,
    response_model=SweepOut,
    responses=error_responses(404, 409),
)
def rename_sweep(sweep_id: SweepId, update: SweepUpdateBody, engine: EngineDep) -> SweepOut:
    """Rename the sweep; 409 when another sweep has that name (planned grids, ``POST
    /api/reproduce`` and ``empc reproduce``, find their sweep by name: a renamed grid sweep is
    no longer resumed, the grid starts a new one)."""
    try:
        queries.rename_sweep(engine, sweep_id, update.name)
    except ValueError as error:
        raise queue_refusal(error) from None
    with read_session(engine) as session:
        return sweep_out(session, queries.get_sweep(session, sweep_id))


@router.delete(
    "/{sweep_id}",
    status_code=204,
    dependencies=TOKEN_REQUIRED,
    responses=error_responses(404, 409),
)
def delete_sweep(
    sweep_id: SweepId,
    engine: EngineDep,
    settings: SettingsDep,
    force: Annotated[
        bool,
        Query(
            description="Also delete the sweep's queued and running runs (running ones are "
            "stopped by their workers: their next write is refused)."
        ),
    ] = False,
) -> Response:
    """Delete the sweep with all its runs, their metrics, traces and artifact files. 409 while
    runs of it are queued or running, unless ``force=true``."""
    queue.delete_sweep(engine, sweep_id, force=force, data_dir=settings.data_dir)
    return Response(status_code=204)

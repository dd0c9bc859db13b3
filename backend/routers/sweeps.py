"""``/api/sweeps``: queue a grid of runs as one sweep; list and read sweeps."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from backend.dependencies import TOKEN_REQUIRED, EngineDep, SessionDep, SettingsDep, SweepId
from backend.run_listing import DEFAULT_PAGE_SIZE, MAX_PAGE_SIZE
from backend.schemas import MAX_ID, NAME_MAX_CHARS, Page, SweepCreate, SweepCreated, SweepOut
from backend.store import get_run, get_sweep, list_sweeps, run_out, sweep_out
from backend.submission import default_run_name, stored_value_error, sweep_configs
from db import queue
from db.engine import read_session

router = APIRouter(prefix="/api/sweeps", tags=["sweeps"])


@router.post("", status_code=201, dependencies=TOKEN_REQUIRED, response_model=SweepCreated)
def create_sweep(request: SweepCreate, engine: EngineDep, settings: SettingsDep) -> SweepCreated:
    configs = sweep_configs(request, settings.max_sweep_runs)
    grid = {
        "algorithms": request.algorithms,
        "rho_c": request.rho_c,
        "seeds": request.seeds,
        "base": request.base,
        "hyperparameters": request.hyperparameters,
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
        )
    except ValueError as error:
        raise stored_value_error(error) from None
    with read_session(engine) as session:
        return SweepCreated(
            sweep=sweep_out(session, get_sweep(session, sweep_id)),
            runs=[run_out(get_run(session, run_id)) for run_id in run_ids],
        )


@router.get("", response_model=Page[SweepOut])
def sweeps_page(
    session: SessionDep,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE_SIZE)] = DEFAULT_PAGE_SIZE,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> Page[SweepOut]:
    items, total = list_sweeps(session, limit, offset)
    return Page[SweepOut](items=items, total=total, limit=limit, offset=offset)


@router.get("/{sweep_id}", response_model=SweepOut)
def read_sweep(sweep_id: SweepId, session: SessionDep) -> SweepOut:
    return sweep_out(session, get_sweep(session, sweep_id))

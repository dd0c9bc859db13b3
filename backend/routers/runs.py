"""``/api/runs``: submit, list, read, cancel, retry, clone and delete runs."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Response
from sqlalchemy import Engine

from backend.dependencies import TOKEN_REQUIRED, EngineDep, RunId, SessionDep, SettingsDep
from backend.run_listing import RunListQuery
from backend.schemas import CloneRequest, Page, RunOut, RunSubmission
from backend.store import get_run, list_runs, run_out
from backend.submission import cloned_config, default_run_name, stored_value_error
from db import queue
from db.engine import read_session
from db.models import FINISHED_STATUSES, RunStatus

router = APIRouter(prefix="/api/runs", tags=["runs"])


def _read_run(engine: Engine, run_id: int) -> RunOut:
    with read_session(engine) as session:
        return run_out(get_run(session, run_id))


@router.post("", status_code=201, dependencies=TOKEN_REQUIRED, response_model=RunOut)
def submit_run(submission: RunSubmission, engine: EngineDep) -> RunOut:
    config = submission.run_config()
    try:
        run_id = queue.enqueue(
            engine,
            config.model_dump(mode="json"),
            name=submission.name or default_run_name(config),
            tags=submission.tags,
        )
    except ValueError as error:
        raise stored_value_error(error) from None
    return _read_run(engine, run_id)


@router.get("", response_model=Page[RunOut])
def runs_page(session: SessionDep, listing: Annotated[RunListQuery, Query()]) -> Page[RunOut]:
    runs, total = list_runs(session, listing.filters(), listing.sort, listing.limit, listing.offset)
    return Page[RunOut](
        items=[run_out(run) for run in runs],
        total=total,
        limit=listing.limit,
        offset=listing.offset,
    )


@router.get("/{run_id}", response_model=RunOut)
def read_run(run_id: RunId, session: SessionDep) -> RunOut:
    return run_out(get_run(session, run_id))


@router.post("/{run_id}/cancel", dependencies=TOKEN_REQUIRED, response_model=RunOut)
def cancel_run(run_id: RunId, engine: EngineDep) -> RunOut:
    before = _read_run(engine, run_id)
    if before.status in FINISHED_STATUSES:
        raise HTTPException(409, f"run {run_id} is already {before.status}")
    try:
        after = queue.cancel(engine, run_id)
    except queue.RunNotFound:
        raise HTTPException(404, f"run {run_id} not found") from None
    if after in (RunStatus.SUCCEEDED, RunStatus.FAILED):
        raise HTTPException(
            409, f"run {run_id} finished ({after.value}) before it could be cancelled"
        )
    return _read_run(engine, run_id)


@router.post("/{run_id}/retry", dependencies=TOKEN_REQUIRED, response_model=RunOut)
def retry_run(run_id: RunId, engine: EngineDep) -> RunOut:
    try:
        queue.retry(engine, run_id)
    except queue.RunNotFound:
        raise HTTPException(404, f"run {run_id} not found") from None
    except queue.InvalidTransition as error:
        raise HTTPException(409, str(error)) from None
    return _read_run(engine, run_id)


@router.post("/{run_id}/clone", status_code=201, dependencies=TOKEN_REQUIRED, response_model=RunOut)
def clone_run(run_id: RunId, engine: EngineDep, request: CloneRequest | None = None) -> RunOut:
    request = request or CloneRequest()
    source = _read_run(engine, run_id)
    config = cloned_config(source.config, request.overrides)
    # A clone of a re-evaluation scores the same checkpoints: it points at the same trained run.
    trained = config.reevaluation.source_run_id if config.reevaluation is not None else None
    try:
        run_id = queue.enqueue(
            engine,
            config.model_dump(mode="json"),
            name=request.name or default_run_name(config),
            tags=source.tags if request.tags is None else request.tags,
            source_run_id=trained,
        )
    except queue.RunNotFound:
        raise HTTPException(
            409, f"run {run_id} re-evaluated run {trained}, which no longer exists"
        ) from None
    except ValueError as error:
        raise stored_value_error(error) from None
    return _read_run(engine, run_id)


@router.delete("/{run_id}", status_code=204, dependencies=TOKEN_REQUIRED)
def delete_run(run_id: RunId, engine: EngineDep, settings: SettingsDep) -> Response:
    try:
        queue.delete_run(engine, run_id, data_dir=settings.data_dir)
    except queue.RunNotFound:
        raise HTTPException(404, f"run {run_id} not found") from None
    except queue.InvalidTransition as error:
        raise HTTPException(409, str(error)) from None
    return Response(status_code=204)

"""``/api/runs``: submit, list, read, edit (name, tags, notes), cancel, retry, clone and delete
runs."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response
from sqlalchemy import Engine

from backend.caching import NOT_MODIFIED, RunCachingDep
from backend.dependencies import TOKEN_REQUIRED, EngineDep, RunId, SessionDep, SettingsDep
from backend.responses import run_out
from backend.run_listing import RunListQuery
from backend.run_models import RunSubmission, submission_config
from backend.schemas import (
    CloneBody,
    CloneRequest,
    Page,
    RunOut,
    RunUpdateBody,
    error_responses,
)
from backend.submission import cloned_config, default_run_name, queue_refusal
from db import queries, queue
from db.engine import read_session
from db.errors import InvalidTransition
from db.models import FINISHED_STATUSES, RunStatus

router = APIRouter(prefix="/api/runs", tags=["runs"])


def _read_run(engine: Engine, run_id: int) -> RunOut:
    with read_session(engine) as session:
        return run_out(queries.get_run(session, run_id))


@router.post("", status_code=201, dependencies=TOKEN_REQUIRED, response_model=RunOut)
def submit_run(submission: RunSubmission, engine: EngineDep) -> RunOut:
    """Queue a run. The body is a RunConfig of one algorithm (``oneOf`` by ``algorithm``) with
    an optional name, tags and queue priority."""
    config = submission_config(submission)
    try:
        run_id = queue.enqueue(
            engine,
            config.model_dump(mode="json"),
            name=getattr(submission, "name", None) or default_run_name(config),
            tags=getattr(submission, "tags", []),
            priority=getattr(submission, "priority", queue.DEFAULT_PRIORITY),
        )
    except ValueError as error:
        raise queue_refusal(error) from None
    return _read_run(engine, run_id)


@router.get("", response_model=Page[RunOut])
def runs_page(session: SessionDep, listing: Annotated[RunListQuery, Query()]) -> Page[RunOut]:
    runs, total = queries.list_runs(
        session, listing.filters(), sort=listing.sort, limit=listing.limit, offset=listing.offset
    )
    return Page[RunOut](
        items=[run_out(run) for run in runs],
        total=total,
        limit=listing.limit,
        offset=listing.offset,
    )


@router.get("/{run_id}", response_model=RunOut, responses={**NOT_MODIFIED, **error_responses(404)})
def read_run(run_id: RunId, session: SessionDep, caching: RunCachingDep) -> RunOut:
    caching.revalidate(run_id)
    return run_out(queries.get_run(session, run_id))


@router.patch(
    "/{run_id}",
    dependencies=TOKEN_REQUIRED,
    response_model=RunOut,
    responses=error_responses(404),
)
def update_run(run_id: RunId, update: RunUpdateBody, engine: EngineDep) -> RunOut:
    """Change the run's name, tags and/or notes (absent fields are kept), in any status. The
    edit changes the ETag of a finished run's data, so cached responses are refreshed."""
    try:
        queries.update_run(engine, run_id, name=update.name, tags=update.tags, notes=update.notes)
    except ValueError as error:
        raise queue_refusal(error) from None
    return _read_run(engine, run_id)


@router.post(
    "/{run_id}/cancel",
    dependencies=TOKEN_REQUIRED,
    response_model=RunOut,
    responses=error_responses(404, 409),
)
def cancel_run(run_id: RunId, engine: EngineDep) -> RunOut:
    """Cancel a queued run at once, or ask a running one to stop (``cancel_requested``)."""
    before = _read_run(engine, run_id)
    if RunStatus(before.status) in FINISHED_STATUSES:
        raise InvalidTransition(run_id, before.status, "cancel (it already finished)")
    after = queue.cancel(engine, run_id)
    if after in (RunStatus.SUCCEEDED, RunStatus.FAILED):
        raise InvalidTransition(run_id, after.value, "cancel (it finished first)")
    return _read_run(engine, run_id)


@router.post(
    "/{run_id}/retry",
    dependencies=TOKEN_REQUIRED,
    response_model=RunOut,
    responses=error_responses(404, 409),
)
def retry_run(run_id: RunId, engine: EngineDep) -> RunOut:
    """Queue a failed or cancelled run again."""
    queue.retry(engine, run_id)
    return _read_run(engine, run_id)


@router.post(
    "/{run_id}/clone",
    status_code=201,
    dependencies=TOKEN_REQUIRED,
    response_model=RunOut,
    responses=error_responses(404, 409),
)
def clone_run(run_id: RunId, engine: EngineDep, request: CloneBody | None = None) -> RunOut:
    """Queue a copy of a run's config with ``overrides`` applied (and the source's priority,
    unless ``priority`` is given)."""
    request = request or CloneRequest()
    source = _read_run(engine, run_id)
    config = cloned_config(source.config, request.overrides)
    # A clone of a re-evaluation scores the same checkpoints: it points at the same trained run.
    trained = config.reevaluation.source_run_id if config.reevaluation is not None else None
    try:
        new_id = queue.enqueue(
            engine,
            config.model_dump(mode="json"),
            name=request.name or default_run_name(config),
            tags=source.tags if request.tags is None else request.tags,
            source_run_id=trained,
            priority=source.priority if request.priority is None else request.priority,
        )
    except queue.RunNotFound:
        raise InvalidTransition(
            run_id, "a re-evaluation", f"clone (its trained run {trained} no longer exists)"
        ) from None
    except ValueError as error:
        raise queue_refusal(error) from None
    return _read_run(engine, new_id)


@router.delete(
    "/{run_id}", status_code=204, dependencies=TOKEN_REQUIRED, responses=error_responses(404, 409)
)
def delete_run(run_id: RunId, engine: EngineDep, settings: SettingsDep) -> Response:
    """Delete a run that is not running (with its metrics, traces and artifact files)."""
    queue.delete_run(engine, run_id, data_dir=settings.data_dir)
    return Response(status_code=204)

"""``/api/published-results``: restore the published results (``docs/results/``) into this
database, the dashboard's "Load the published results" on first start.

The same restore as ``empc restore-published``: ``db.restore_export.restore_published`` of the
recipe ``worker.config.grids.published.PUBLISHED_RESULTS`` (four sweeps, in the export's order),
idempotent. ``POST`` restores synchronously (seconds) and answers the counts; while it runs,
``GET`` says which sweep of how many it is at, for the page's progress line.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

from fastapi import APIRouter, Request
from pydantic import BaseModel, Field

from backend.dependencies import TOKEN_REQUIRED, EngineDep, SettingsDep
from backend.schemas import MessageError, error_responses
from db.errors import Conflict
from db.restore_export import (
    PlannedRestore,
    PublishedResultsMissing,
    published_results_dir,
    restore_published,
)
from worker.config.grids.published import PUBLISHED_RESULTS, published_sweeps

router = APIRouter(tags=["sweeps"])


@dataclass
class _Progress:
    """One app's restore in progress (handlers run in a thread pool: one restore at a time)."""

    lock: threading.Lock
    step: int | None = None  # 0-based index of the sweep being restored; None: idle
    sweep: str | None = None


def _progress(request: Request) -> _Progress:
    state = request.app.state
    if not hasattr(state, "published_progress"):
        state.published_progress = _Progress(threading.Lock())
    progress: _Progress = state.published_progress
    return progress


class PublishedStatus(BaseModel):
    available: bool = Field(description="The server has the export (EMPC_PUBLISHED_RESULTS_DIR).")
    reason: str | None = Field(description="Why it is not available, else null.")
    restoring: bool = Field(description="A POST is restoring it now.")
    step: int | None = Field(description="1-based sweep being restored now, else null.")
    steps: int = Field(description="Sweeps the published results have.")
    sweep: str | None = Field(description="The name of the sweep being restored, else null.")


class RestoredSweepOut(BaseModel):
    sweep: str = Field(description="The sweep's name in this database.")
    sweep_id: int = Field(description="Its id (the export's old id when restored in order).")
    export_sweep_id: int | None = Field(description="The export's sweep id its rows came from.")
    planned: int = Field(description="Runs the grid plans.")
    in_export: int = Field(description="Planned runs the export holds.")
    restored: int = Field(description="Runs written by this call.")
    already_present: int = Field(description="Runs the sweep held already (restoring twice).")


class PublishedOut(BaseModel):
    sweeps: list[RestoredSweepOut] = Field(description="One per sweep, in the recipe's order.")
    restored: int = Field(description="Runs written by this call (0 when restored before).")


@router.get("/api/published-results", response_model=PublishedStatus)
def published_status(request: Request, settings: SettingsDep) -> PublishedStatus:
    """Whether the published results can be restored here, and the progress of a restore."""
    progress = _progress(request)
    reason = None
    try:
        published_results_dir(settings.published_results_dir)
    except PublishedResultsMissing as error:
        reason = str(error)
    return PublishedStatus(
        available=reason is None,
        reason=reason,
        restoring=progress.step is not None,
        step=None if progress.step is None else progress.step + 1,
        steps=len(PUBLISHED_RESULTS),
        sweep=progress.sweep,
    )


@router.post(
    "/api/published-results",
    response_model=PublishedOut,
    dependencies=TOKEN_REQUIRED,
    responses={
        **error_responses(403),
        404: {
            "model": MessageError,
            "description": "The server has no published export (EMPC_PUBLISHED_RESULTS_DIR).",
        },
        409: {"model": MessageError, "description": "A restore is running already."},
    },
)
def restore_published_results(
    request: Request, engine: EngineDep, settings: SettingsDep
) -> PublishedOut:
    """Restore the published results' four sweeps (`empc restore-published`); idempotent."""
    directory = published_results_dir(settings.published_results_dir)
    progress = _progress(request)
    if not progress.lock.acquire(blocking=False):
        raise Conflict("the published results are being restored already")
    try:
        steps = published_sweeps(directory)

        def on_step(index: int, step: PlannedRestore) -> None:
            progress.step, progress.sweep = index, step.name

        results = restore_published(engine, directory, steps, on_step)
    finally:
        progress.step = progress.sweep = None
        progress.lock.release()
    sweeps = [
        RestoredSweepOut(
            sweep=result.sweep,
            sweep_id=result.sweep_id or 0,
            export_sweep_id=step.export_sweep_id,
            planned=result.planned,
            in_export=result.in_export,
            restored=result.restored,
            already_present=result.already_present,
        )
        for step, result in zip(steps, results, strict=True)
    ]
    return PublishedOut(sweeps=sweeps, restored=sum(s.restored for s in sweeps))

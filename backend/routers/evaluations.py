"""A run's evaluations: its own final evaluation, and re-evaluations of its stored checkpoints."""

from __future__ import annotations

from fastapi import APIRouter

from backend.dependencies import TOKEN_REQUIRED, EngineDep, RunId, SessionDep, SettingsDep
from backend.responses import evaluations_of, reevaluation_checkpoints, run_out
from backend.schemas import (
    EvaluationBody,
    EvaluationRequest,
    EvaluationsOut,
    RunOut,
    error_responses,
)
from backend.submission import queue_refusal, reevaluation_run_config
from db import queries, queue
from db.engine import read_session
from worker.config import REEVALUATION_TAG, reevaluation_run_name

router = APIRouter(prefix="/api/runs", tags=["evaluations"])


@router.get("/{run_id}/evaluations", response_model=EvaluationsOut, responses=error_responses(404))
def run_evaluations(run_id: RunId, session: SessionDep, settings: SettingsDep) -> EvaluationsOut:
    """The run's own final evaluation and every re-evaluation of it, oldest first."""
    return evaluations_of(session, queries.get_run(session, run_id), settings.data_dir)


@router.post(
    "/{run_id}/evaluations",
    status_code=202,
    dependencies=TOKEN_REQUIRED,
    response_model=RunOut,
    responses=error_responses(404, 409),
)
def reevaluate_run(
    run_id: RunId,
    engine: EngineDep,
    settings: SettingsDep,
    request: EvaluationBody | None = None,
) -> RunOut:
    """Queue a run that evaluates this run's stored checkpoints with other evaluation settings.

    202: the queued re-evaluation run (``source_run_id`` = this run). Only a succeeded learned
    run with a final checkpoint can be re-evaluated, and only with settings its policy can take
    (else 409).
    """
    request = request or EvaluationRequest()
    with read_session(engine) as session:
        source = queries.get_run(session, run_id)
        checkpoints = reevaluation_checkpoints(session, source, settings.data_dir)
        source_config = dict(source.config or {})
    config, overrides = reevaluation_run_config(
        source_config, request.overrides, source_run_id=run_id, checkpoints=checkpoints
    )
    try:
        new_id = queue.enqueue(
            engine,
            config.model_dump(mode="json"),
            name=reevaluation_run_name(run_id, overrides),
            tags=[REEVALUATION_TAG],
            source_run_id=run_id,
        )
    except ValueError as error:  # (RunNotFound, deleted in the meantime, is a 404)
        raise queue_refusal(error) from None
    with read_session(engine) as session:
        return run_out(queries.get_run(session, new_id))

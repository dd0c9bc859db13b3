"""``/api/studies``: hyperparameter studies (Optuna), their trials, best result and CSV."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query
from fastapi.responses import StreamingResponse
from pydantic import ValidationError
from sqlalchemy.orm import Session

from backend.csv_export import csv_response
from backend.dependencies import TOKEN_REQUIRED, EngineDep, SessionDep
from backend.errors import InvalidRequest, validation_error_items
from backend.run_listing import DEFAULT_PAGE_SIZE, MAX_PAGE_SIZE
from backend.run_models import given
from backend.schemas import Page, error_responses
from backend.study_schemas import (
    IntermediateOut,
    SearchParameterOut,
    StudyBody,
    StudyDetailOut,
    StudyOut,
    StudyTrialOut,
    TrialRunOut,
)
from backend.values import MAX_ID
from db import studies
from db.engine import read_session
from db.models import Study
from worker.config.study import resolve_study, trial_config

router = APIRouter(prefix="/api/studies", tags=["studies"])

StudyId = Annotated[int, Path(ge=1, le=MAX_ID, description="Study id.")]
CSV_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {"content": {"text/csv": {}}, "description": "A CSV attachment."}
}


def _study_out(row: Study, views: list[studies.TrialView], best: studies.Best | None) -> StudyOut:
    return StudyOut(
        id=row.id,
        uuid=row.uuid,
        name=row.name,
        algorithm=row.algorithm,
        rho_c=row.rho_c,
        status=row.status,
        objective=row.objective,
        n_trials=row.n_trials,
        parallel_trials=row.parallel_trials,
        seeds_per_trial=row.seeds_per_trial,
        sampler=row.sampler,
        sampler_seed=row.sampler_seed,
        pruner=row.pruner,
        pruner_startup_trials=row.pruner_startup_trials,
        pruner_warmup_steps=row.pruner_warmup_steps,
        tags=list(row.tags or []),
        trials_asked=row.trials_asked,
        trial_counts=studies.trial_counts(views),
        best_value=best.trial.value if best else None,
        best_trial=best.trial.number if best else None,
        search_space=[SearchParameterOut(**parameter) for parameter in row.search_space],
        overrides=dict(row.overrides or {}),
        optuna_study_name=row.optuna_study_name,
        created_at=row.created_at,
        finished_at=row.finished_at,
    )


def _trial_out(view: studies.TrialView) -> StudyTrialOut:
    trial = view.trial
    steps = sorted((int(step), value) for step, value in (trial.intermediate or {}).items())
    return StudyTrialOut(
        number=trial.number,
        state=trial.state,
        params=dict(trial.params),
        value=trial.value,
        intermediate=[IntermediateOut(step=step, value=value) for step, value in steps],
        pruned_step=trial.pruned_step,
        error=trial.error,
        runs=[TrialRunOut(run_id=r, status=s, value=v) for r, s, v in view.runs],
        created_at=trial.created_at,
        finished_at=trial.finished_at,
    )


def study_detail(session: Session, study_id: int) -> StudyDetailOut:
    row = studies.get_study(session, study_id)
    views = studies.trial_views(session, row)
    best = studies.best_trial(session, views)
    return StudyDetailOut(
        **_study_out(row, views, best).model_dump(),
        trials=[_trial_out(view) for view in views],
        best_params=dict(best.trial.params) if best else None,
        best_run_id=best.run_id if best else None,
        best_config=best.config if best else None,
        importances=row.importances,
    )


@router.post(
    "",
    status_code=201,
    dependencies=TOKEN_REQUIRED,
    response_model=StudyDetailOut,
    responses=error_responses(409),
)
def create_study(request: StudyBody, engine: EngineDep) -> StudyDetailOut:
    """Start a study: its first ``parallel_trials`` trials are queued as runs at once, workers
    ask the rest as trials finish. 422 names the field of an unknown hyperparameter, bounds
    outside the algorithm's own, or a config RunConfig refuses."""
    values = request.model_dump(mode="json", exclude={"config"})
    values["config"] = given(request.config)
    try:
        plan = resolve_study(values)
    except ValidationError as error:
        raise InvalidRequest(validation_error_items(error, ("body",))) from None
    study_id = studies.create_study(engine, plan.as_dict(), trial_config)
    with read_session(engine) as session:
        return study_detail(session, study_id)


@router.get("", response_model=Page[StudyOut])
def studies_page(
    session: SessionDep,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE_SIZE)] = DEFAULT_PAGE_SIZE,
    offset: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
) -> Page[StudyOut]:
    rows, total = studies.list_studies(session, limit=limit, offset=offset)
    items = []
    for row in rows:
        views = studies.trial_views(session, row, with_runs=False)  # counts and best value only
        items.append(_study_out(row, views, studies.best_trial(session, views)))
    return Page[StudyOut](items=items, total=total, limit=limit, offset=offset)


@router.get("/{study_id}", response_model=StudyDetailOut, responses=error_responses(404))
def read_study(study_id: StudyId, session: SessionDep) -> StudyDetailOut:
    """The study with its trials, best parameters, best run and parameter importances."""
    return study_detail(session, study_id)


@router.post(
    "/{study_id}/stop",
    dependencies=TOKEN_REQUIRED,
    response_model=StudyDetailOut,
    responses=error_responses(404),
)
def stop_study(study_id: StudyId, engine: EngineDep) -> StudyDetailOut:
    """Ask no more trials and cancel the unfinished trials' runs (they keep their records).
    A finished study is left as it is."""
    studies.stop_study(engine, study_id)
    with read_session(engine) as session:
        return study_detail(session, study_id)


TRIAL_COLUMNS = ("number", "state", "value", "pruned_step", "run_ids", "error")


@router.get(
    "/{study_id}/trials.csv",
    response_class=StreamingResponse,
    responses={**CSV_RESPONSE, **error_responses(404)},
)
def trials_csv(study_id: StudyId, session: SessionDep) -> StreamingResponse:
    """One row per trial: its state, value, each parameter (``param_<name>``) and runs."""
    row = studies.get_study(session, study_id)
    views = studies.trial_views(session, row)
    names = [parameter["name"] for parameter in row.search_space]
    header = [*TRIAL_COLUMNS[:4], *(f"param_{name}" for name in names), *TRIAL_COLUMNS[4:]]
    rows = [
        [
            view.trial.number,
            view.trial.state,
            view.trial.value,
            view.trial.pruned_step,
            *(view.trial.params.get(name) for name in names),
            [run_id for run_id, _, _ in view.runs if run_id is not None],
            view.trial.error,
        ]
        for view in views
    ]
    return csv_response(f"study-{row.id}-trials", header, rows)

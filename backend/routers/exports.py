"""CSV downloads of run lists, comparisons, episodes and traces (see backend.csv_export)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi.responses import StreamingResponse

from backend.comparison import compare_runs
from backend.csv_export import csv_response
from backend.dependencies import RunId, SessionDep, TraceCacheDep
from backend.responses import (
    EPISODE_CSV_COLUMNS,
    EVALUATION_EPISODE_COLUMNS,
    OUTCOME_KEYS,
    SUMMARY_KEYS,
    episode_csv_row,
    evaluation_episode_row,
    run_out,
)
from backend.routers.compare import CompareIds, parse_ids
from backend.run_listing import RunCsvQuery
from backend.run_selection import SELECTION_PARAMETER, SweepSelection, run_selection
from backend.schemas import MethodParts, RunOut, error_responses
from backend.trace_query import TraceCsvQuery, parse_episode
from db import queries

router = APIRouter(tags=["csv"])

CSV_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {"content": {"text/csv": {}}, "description": "A CSV attachment."}
}
METHOD_COLUMNS: tuple[str, ...] = tuple(MethodParts.model_fields)
RUN_COLUMNS = (
    "id",
    "name",
    "algorithm",
    *METHOD_COLUMNS,
    "status",
    "progress",
    "rho_c",
    "seed",
    "total_steps",
    *SUMMARY_KEYS,
    "action_selection",
    "tags",
    "sweep_id",
    "source_run_id",
    "created_at",
    "started_at",
    "finished_at",
    "error",
    "notes",
    "uuid",
)


def _run_row(run: RunOut) -> list[Any]:
    summary = run.summary.model_dump(by_alias=True)
    return [
        run.id,
        run.name,
        run.algorithm,
        *(getattr(run, column) for column in METHOD_COLUMNS),
        run.status,
        run.progress,
        run.rho_c,
        run.seed,
        run.config.get("total_steps"),
        *(summary[key] for key in SUMMARY_KEYS),
        run.action_selection,
        run.tags,
        run.sweep_id,
        run.source_run_id,
        run.created_at,
        run.started_at,
        run.finished_at,
        run.error,
        run.notes,
        run.uuid,
    ]


@router.get("/api/runs.csv", response_class=StreamingResponse, responses=CSV_RESPONSE)
def runs_csv(session: SessionDep, listing: Annotated[RunCsvQuery, Query()]) -> StreamingResponse:
    runs, _ = queries.list_runs(
        session, listing.filters(), sort=listing.sort, limit=listing.limit, offset=listing.offset
    )
    return csv_response("runs", RUN_COLUMNS, [_run_row(run_out(run)) for run in runs])


@router.get(
    "/api/compare.csv",
    response_class=StreamingResponse,
    responses={**CSV_RESPONSE, **error_responses(404)},
)
def compare_csv(session: SessionDep, ids: CompareIds) -> StreamingResponse:
    comparison = compare_runs(queries.get_runs(session, parse_ids(ids)))
    header = ["algorithm", *METHOD_COLUMNS, "rho_c", "n", "run_ids"]
    for key in SUMMARY_KEYS:
        header += [f"{key}_mean", f"{key}_std"]
    header += [f"{key}_sum" for key in OUTCOME_KEYS]
    rows = []
    for cell in comparison.matrix.cells:
        mean, std = cell.mean.model_dump(by_alias=True), cell.std.model_dump(by_alias=True)
        row: list[Any] = [cell.algorithm, *(getattr(cell, column) for column in METHOD_COLUMNS)]
        row += [cell.rho_c, cell.n, cell.run_ids]
        for key in SUMMARY_KEYS:
            row += [mean[key], std[key]]
        row += [getattr(cell.sum, key) for key in OUTCOME_KEYS]
        rows.append(row)
    return csv_response("compare", header, rows)


@router.get(
    "/api/runs/{run_id}/episodes.csv",
    response_class=StreamingResponse,
    responses={**CSV_RESPONSE, **error_responses(404)},
)
def episodes_csv(run_id: RunId, session: SessionDep) -> StreamingResponse:
    run = queries.get_run(session, run_id)
    rows = [episode_csv_row(m) for m in queries.list_episodes(session, run.id)]
    return csv_response(f"run-{run.id}-episodes", EPISODE_CSV_COLUMNS, rows)


def _evaluation_episode_rows(session: Any, run_ids: list[int]) -> list[list[Any]]:
    return [evaluation_episode_row(e) for e in queries.list_evaluation_episodes(session, run_ids)]


@router.get(
    "/api/runs/{run_id}/evaluation_episodes.csv",
    response_class=StreamingResponse,
    responses={**CSV_RESPONSE, **error_responses(404)},
)
def run_evaluation_episodes_csv(run_id: RunId, session: SessionDep) -> StreamingResponse:
    """Every episode of the run's final evaluation (current attempt), one row each."""
    run = queries.get_run(session, run_id)
    rows = _evaluation_episode_rows(session, [run.id])
    return csv_response(f"run-{run.id}-evaluation-episodes", EVALUATION_EPISODE_COLUMNS, rows)


@router.get(
    "/api/evaluation_episodes.csv",
    response_class=StreamingResponse,
    responses={**CSV_RESPONSE, **error_responses(404, 422)},
    openapi_extra={"parameters": [SELECTION_PARAMETER]},
)
def evaluation_episodes_csv(request: Request, session: SessionDep) -> StreamingResponse:
    """The final-evaluation episodes of many runs (a sweep's or the listed ones), for paired
    statistics: episode ``index`` of set ``test`` started from the same state in every run with
    the same ``evaluation.starts_seed``. Give ``sweep_id`` or ``ids``, not both."""
    selection = run_selection(request)
    if isinstance(selection, SweepSelection):
        run_ids = queries.sweep_run_ids(session, selection.sweep_id)
        name = f"sweep-{selection.sweep_id}-evaluation-episodes"
    else:
        run_ids = queries.existing_run_ids(session, parse_ids(selection.ids))
        name = "evaluation-episodes"
    rows = _evaluation_episode_rows(session, run_ids)
    return csv_response(name, EVALUATION_EPISODE_COLUMNS, rows)


@router.get(
    "/api/runs/{run_id}/trace.csv",
    response_class=StreamingResponse,
    responses={**CSV_RESPONSE, **error_responses(404)},
)
def trace_csv(
    run_id: RunId,
    session: SessionDep,
    cache: TraceCacheDep,
    query: Annotated[TraceCsvQuery, Query()],
) -> StreamingResponse:
    run = queries.get_run(session, run_id)
    episode, arrays = queries.load_trace(session, run, parse_episode(query.episode), cache=cache)
    names = list(arrays)
    rows = zip(*(arrays[name].tolist() for name in names), strict=True)
    return csv_response(f"run-{run.id}-trace-episode-{episode}", names, rows)

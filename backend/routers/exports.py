"""CSV downloads of run lists, comparisons, episodes and traces (see backend.csv_export)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import StreamingResponse

from backend.csv_export import csv_response
from backend.dependencies import RunId, SessionDep, TraceCacheDep
from backend.routers.compare import IDS_PATTERN, CompareIds, parse_ids
from backend.run_listing import RunCsvQuery
from backend.schemas import MAX_ID, RunOut, error_responses
from backend.store import (
    EVALUATION_EPISODE_COLUMNS,
    OUTCOME_KEYS,
    SUMMARY_KEYS,
    compare_runs,
    episode_metrics,
    evaluation_episode_rows,
    existing_run_ids,
    field_error,
    get_run,
    list_runs,
    load_trace,
    run_out,
    sweep_run_ids,
)
from backend.trace_query import TraceCsvQuery, parse_episode
from worker.config import method_label

router = APIRouter(tags=["csv"])

MAX_EXPORT_RUNS = 1000  # run ids one evaluation-episodes export takes
CSV_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {"content": {"text/csv": {}}, "description": "A CSV attachment."}
}
RUN_COLUMNS = (
    "id",
    "name",
    "algorithm",
    "method",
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
)
EPISODE_COLUMNS = (
    "episode",
    "env_step",
    "train_return",
    "A_f",
    "E_mpc",
    "length",
    "eval_return",
    "cost",
    "eval_A_f",
    "eval_E_mpc",
    "mpc_solves",
    "mpc_time_s",
    "eval_validation_cost",
)


def _run_row(run: RunOut) -> list[Any]:
    summary = run.summary.model_dump(by_alias=True)
    return [
        run.id,
        run.name,
        run.algorithm,
        method_label(run.algorithm, run.config),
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
    ]


@router.get("/api/runs.csv", response_class=StreamingResponse, responses=CSV_RESPONSE)
def runs_csv(session: SessionDep, listing: Annotated[RunCsvQuery, Query()]) -> StreamingResponse:
    runs, _ = list_runs(session, listing.filters(), listing.sort, listing.limit, listing.offset)
    rows = [_run_row(run_out(run)) for run in runs]
    return csv_response("runs", RUN_COLUMNS, rows)


@router.get("/api/compare.csv", response_class=StreamingResponse, responses=CSV_RESPONSE)
def compare_csv(session: SessionDep, ids: CompareIds) -> StreamingResponse:
    comparison = compare_runs(session, parse_ids(ids))
    header = ["algorithm", "method", "rho_c", "n", "run_ids"]
    for key in SUMMARY_KEYS:
        header += [f"{key}_mean", f"{key}_std"]
    header += [f"{key}_sum" for key in OUTCOME_KEYS]
    rows = []
    for cell in comparison.matrix.cells:
        mean, std = cell.mean.model_dump(by_alias=True), cell.std.model_dump(by_alias=True)
        row: list[Any] = [cell.algorithm, cell.method, cell.rho_c, cell.n, cell.run_ids]
        for key in SUMMARY_KEYS:
            row += [mean[key], std[key]]
        row += [getattr(cell.sum, key) for key in OUTCOME_KEYS]
        rows.append(row)
    return csv_response("compare", header, rows)


@router.get(
    "/api/runs/{run_id}/episodes.csv", response_class=StreamingResponse, responses=CSV_RESPONSE
)
def episodes_csv(run_id: RunId, session: SessionDep) -> StreamingResponse:
    run = get_run(session, run_id)
    metrics = episode_metrics(session, run, after=-1, limit=10_000_000)
    rows = [
        [
            m.episode,
            m.env_step,
            m.train_return,
            m.A_f,
            m.E_mpc,
            m.length,
            m.eval_return,
            m.eval_cost,
            m.eval_A_f,
            m.eval_E_mpc,
            m.eval_mpc_solves,
            m.eval_mpc_time_s,
            m.eval_validation_cost,
        ]
        for m in metrics
    ]
    return csv_response(f"run-{run.id}-episodes", EPISODE_COLUMNS, rows)


@router.get(
    "/api/runs/{run_id}/evaluation_episodes.csv",
    response_class=StreamingResponse,
    responses={**CSV_RESPONSE, **error_responses(404, 422, 503)},
)
def run_evaluation_episodes_csv(run_id: RunId, session: SessionDep) -> StreamingResponse:
    """Every episode of the run's final evaluation (current attempt), one row each."""
    run = get_run(session, run_id)
    rows = evaluation_episode_rows(session, [run.id])
    return csv_response(f"run-{run.id}-evaluation-episodes", EVALUATION_EPISODE_COLUMNS, rows)


@router.get(
    "/api/evaluation_episodes.csv",
    response_class=StreamingResponse,
    responses={**CSV_RESPONSE, **error_responses(404, 422, 503)},
)
def evaluation_episodes_csv(
    session: SessionDep,
    sweep_id: Annotated[
        int | None, Query(ge=1, le=MAX_ID, description="The runs of this sweep.")
    ] = None,
    ids: Annotated[
        str | None,
        Query(
            min_length=1,
            max_length=MAX_EXPORT_RUNS * 11,
            pattern=IDS_PATTERN,
            description=f"Comma list of run ids (at most {MAX_EXPORT_RUNS}).",
        ),
    ] = None,
) -> StreamingResponse:
    """The final-evaluation episodes of many runs (a sweep's or the listed ones), for paired
    statistics: episode ``index`` of set ``test`` started from the same state in every run with
    the same ``evaluation.starts_seed``. Give ``sweep_id`` or ``ids``, not both."""
    if (sweep_id is None) == (ids is None):
        raise field_error("sweep_id", "give either sweep_id or ids (a comma list of run ids)")
    if sweep_id is not None:
        run_ids, name = sweep_run_ids(session, sweep_id), f"sweep-{sweep_id}-evaluation-episodes"
    else:
        assert ids is not None
        run_ids = existing_run_ids(session, parse_ids(ids, MAX_EXPORT_RUNS))
        name = "evaluation-episodes"
    return csv_response(name, EVALUATION_EPISODE_COLUMNS, evaluation_episode_rows(session, run_ids))


@router.get(
    "/api/runs/{run_id}/trace.csv", response_class=StreamingResponse, responses=CSV_RESPONSE
)
def trace_csv(
    run_id: RunId,
    session: SessionDep,
    cache: TraceCacheDep,
    query: Annotated[TraceCsvQuery, Query()],
) -> StreamingResponse:
    run = get_run(session, run_id)
    episode, arrays = load_trace(session, run, parse_episode(query.episode), cache)
    names = list(arrays)
    columns = [arrays[name].tolist() for name in names]
    rows = zip(*columns, strict=True)
    return csv_response(f"run-{run.id}-trace-episode-{episode}", names, rows)

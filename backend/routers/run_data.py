"""Per-run data: incremental episodes, downsampled traces and the live event stream."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Header, Query, Request, Response
from fastapi.responses import StreamingResponse
from sqlalchemy import Engine
from starlette.concurrency import run_in_threadpool

from backend.caching import NOT_MODIFIED, RunCachingDep
from backend.dependencies import EngineDep, RunId, SessionDep, SettingsDep, TraceCacheDep
from backend.downsampling import downsample_columns, min_points_for
from backend.responses import episode_rows, run_out
from backend.schemas import EpisodesOut, TraceOut, error_responses
from backend.sse import format_comment, format_event
from backend.trace_query import TraceQuery, parse_episode, parse_fields
from db import queries
from db.engine import read_session
from db.errors import TraceNotFound
from db.models import FINISHED_STATUSES

router = APIRouter(prefix="/api/runs", tags=["run data"])

MAX_EPISODES_PER_READ = 10_000
EVENT_BATCH_EPISODES = 1_000  # rows read per poll of an event stream
NO_TRACE_YET: dict[int | str, dict[str, Any]] = {
    204: {
        "description": "No content: `episode=last` of a queued or running run that has no "
        "evaluation trace yet (not an error: it appears after the first evaluation)."
    }
}


@router.get(
    "/{run_id}/episodes",
    response_model=EpisodesOut,
    responses={**NOT_MODIFIED, **error_responses(404)},
)
def run_episodes(
    run_id: RunId,
    session: SessionDep,
    caching: RunCachingDep,
    after: Annotated[
        int, Query(ge=-1, le=2**31 - 1, description="Only episodes with a larger index.")
    ] = -1,
    limit: Annotated[int, Query(ge=1, le=MAX_EPISODES_PER_READ)] = MAX_EPISODES_PER_READ,
) -> EpisodesOut:
    caching.revalidate(run_id)
    run = queries.get_run(session, run_id)
    episodes, evaluations, last = episode_rows(session, run, after, limit)
    summary = run_out(run)
    return EpisodesOut(
        run_id=run.id,
        status=summary.status,
        progress=summary.progress,
        items=episodes,
        evaluations=evaluations,
        last_episode=last,
    )


@router.get(
    "/{run_id}/trace",
    response_model=TraceOut,
    responses={**NO_TRACE_YET, **NOT_MODIFIED, **error_responses(404)},
)
def run_trace(
    run_id: RunId,
    session: SessionDep,
    cache: TraceCacheDep,
    caching: RunCachingDep,
    query: Annotated[TraceQuery, Query()],
) -> TraceOut | Response:
    """The trace of an episode, at most ``max_points`` steps: min/max buckets keep every field's
    extremes when ``max_points`` >= 2 + 2 x (fields other than t), else evenly spaced steps."""
    caching.revalidate(run_id)
    run = queries.get_run(session, run_id)
    wanted = parse_episode(query.episode)
    try:
        episode, columns = queries.load_trace(
            session, run, wanted, fields=parse_fields(query.fields), cache=cache
        )
    except TraceNotFound:
        if wanted is None and not run.is_finished:
            return Response(status_code=204, headers=caching.headers)  # not evaluated yet
        raise
    names = list(columns)
    keep_extremes_of = [name for name in names if name != "t"]
    if query.max_points < min_points_for(len(keep_extremes_of)):
        keep_extremes_of = []
    sampled, original = downsample_columns(columns, query.max_points, keep_extremes_of)
    returned = len(next(iter(sampled.values()))) if sampled else 0
    return TraceOut(
        run_id=run.id,
        episode=episode,
        original_points=original,
        returned_points=returned,
        downsampled=returned < original,
        fields=names,
        points={name: _as_list(values) for name, values in sampled.items()},
    )


def _as_list(values: np.ndarray) -> list[float | None]:
    as_float = np.asarray(values, dtype=np.float64)
    if np.isfinite(as_float).all():
        return list(as_float.tolist())
    return [float(v) if np.isfinite(v) else None for v in as_float]


@router.get(
    "/{run_id}/events",
    response_class=StreamingResponse,
    responses={
        200: {"content": {"text/event-stream": {}}, "description": "Server-sent events."},
        **error_responses(404),
    },
)
async def run_events(
    run_id: RunId,
    request: Request,
    engine: EngineDep,
    settings: SettingsDep,
    after: Annotated[int, Query(ge=-1, le=2**31 - 1)] = -1,
    last_event_id: Annotated[str | None, Header(max_length=12)] = None,
) -> StreamingResponse:
    # EventSource reconnects with the same URL and the id of the last event it saw: resume there.
    if last_event_id is not None and last_event_id.isdigit():
        after = max(after, min(int(last_event_id), 2**31 - 1))
    # Fail before streaming: a 404 (or 503) must be a status code, not an event.
    await run_in_threadpool(_snapshot, engine, run_id, after)
    stream = _event_stream(
        request, engine, run_id, after, settings.sse_poll_interval_s, settings.sse_keepalive_s
    )
    return StreamingResponse(
        stream,
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
    )


JsonObject = dict[str, Any]


def _snapshot(
    engine: Engine, run_id: int, after: int
) -> tuple[JsonObject, list[JsonObject], list[JsonObject], int]:
    with read_session(engine) as session:
        run = queries.get_run(session, run_id)
        episodes, evaluations, last = episode_rows(session, run, after, EVENT_BATCH_EPISODES)
        return (
            run_out(run).model_dump(mode="json"),
            [row.model_dump(mode="json") for row in episodes],
            [row.model_dump(mode="json") for row in evaluations],
            last,
        )


async def _event_stream(
    request: Request, engine: Engine, run_id: int, after: int, poll_s: float, keepalive_s: float
) -> AsyncIterator[str]:
    last_run: JsonObject | None = None
    last_sent = time.monotonic()
    while True:
        try:
            run, episodes, evaluations, after_next = await run_in_threadpool(
                _snapshot, engine, run_id, after
            )
        except Exception as error:  # deleted run or database trouble: tell the client, then stop
            yield format_event("error", {"detail": str(getattr(error, "detail", error))})
            return
        # Episodes first, then the run state, so a finished run's last rows precede "end".
        # In episode order, each episode before its evaluation; event ids are episode indices,
        # so the id a reconnecting EventSource sends back says where to resume.
        rows = [(row["episode"], 0, "episode", row) for row in episodes]
        rows += [(row["episode"], 1, "evaluation", row) for row in evaluations]
        for episode, _, kind, row in sorted(rows, key=lambda item: item[:2]):
            yield format_event(kind, row, event_id=episode)
        caught_up = after_next == after
        after = after_next
        if run != last_run:
            yield format_event("run", run)
            last_run = run
            last_sent = time.monotonic()
        if run["status"] in FINISHED_STATUSES and caught_up:
            yield format_event("end", run)
            return
        if episodes or evaluations:
            last_sent = time.monotonic()
            continue  # more rows may be waiting: read again without sleeping
        if time.monotonic() - last_sent >= keepalive_s:
            yield format_comment("keepalive")
            last_sent = time.monotonic()
        if await request.is_disconnected():
            return
        await asyncio.sleep(poll_s)

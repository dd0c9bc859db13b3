"""A run's log tail and its artifact files (model checkpoints), for download."""

from __future__ import annotations

import re
from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse
from pydantic import BaseModel

from backend.caching import NOT_MODIFIED, RunCachingDep
from backend.csv_export import safe_filename
from backend.dependencies import ArtifactId, RunId, SessionDep, SettingsDep
from backend.schemas import error_responses
from backend.values import UtcDatetime
from db import queries

router = APIRouter(prefix="/api/runs", tags=["run data"])

_UNSAFE_SUFFIX_CHARS = re.compile(r"[^A-Za-z0-9.]")
MAX_SUFFIX_CHARS = 10


class RunLog(BaseModel):
    run_id: int
    log: str


class ArtifactOut(BaseModel):
    id: int
    kind: str
    attempt: int
    size_bytes: int
    sha256: str
    created_at: UtcDatetime
    url: str


@router.get(
    "/{run_id}/log", response_model=RunLog, responses={**NOT_MODIFIED, **error_responses(404)}
)
def run_log(run_id: RunId, session: SessionDep, caching: RunCachingDep) -> RunLog:
    """The last lines the run logged (the worker keeps the tail, about 20,000 characters)."""
    caching.revalidate(run_id)
    return RunLog(run_id=run_id, log=queries.run_log(session, run_id))


@router.get(
    "/{run_id}/artifacts",
    response_model=list[ArtifactOut],
    responses={**NOT_MODIFIED, **error_responses(404)},
)
def run_artifacts(run_id: RunId, session: SessionDep, caching: RunCachingDep) -> list[ArtifactOut]:
    """Files of the run's current attempt, oldest first."""
    caching.revalidate(run_id)
    run = queries.get_run(session, run_id)
    return [
        ArtifactOut(
            id=artifact.id,
            kind=artifact.kind,
            attempt=artifact.attempt,
            size_bytes=artifact.size_bytes,
            sha256=artifact.sha256,
            created_at=artifact.created_at,
            url=f"/api/runs/{run.id}/artifacts/{artifact.id}",
        )
        for artifact in queries.list_artifacts(session, run)
    ]


@router.get(
    "/{run_id}/artifacts/{artifact_id}",
    response_class=FileResponse,
    responses={
        200: {"content": {"application/octet-stream": {}}, "description": "The file."},
        **NOT_MODIFIED,
        **error_responses(404),
    },
)
def download_artifact(
    run_id: RunId,
    artifact_id: ArtifactId,
    session: SessionDep,
    settings: SettingsDep,
    caching: RunCachingDep,
) -> FileResponse:
    caching.revalidate(run_id)
    artifact = queries.artifact_file(session, run_id, artifact_id, settings.data_dir)
    path = (settings.data_dir.resolve() / artifact.path).resolve()
    suffix = _UNSAFE_SUFFIX_CHARS.sub("", Path(artifact.path).suffix)[:MAX_SUFFIX_CHARS] or ".bin"
    # Named after what the file is (run and checkpoint kind), not its stored name: the best
    # checkpoint is stored as ".../best/final_model.zip", which would read "best-final_model".
    name = safe_filename(f"run-{run_id}-{artifact.kind}", suffix)
    # A finished run's tag replaces the file's own (mtime and size); a live run's file keeps it.
    return FileResponse(
        path, media_type="application/octet-stream", filename=name, headers=caching.headers
    )

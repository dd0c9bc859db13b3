"""A run's log tail and its artifact files (model checkpoints), for download."""

from __future__ import annotations

import re
from pathlib import Path

from fastapi import APIRouter, HTTPException
from fastapi.responses import FileResponse
from pydantic import BaseModel
from sqlalchemy import select

from backend.csv_export import safe_filename
from backend.dependencies import ArtifactId, RunId, SessionDep, SettingsDep
from backend.schemas import UtcDatetime
from backend.store import get_run
from db.models import Artifact, Run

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


@router.get("/{run_id}/log", response_model=RunLog)
def run_log(run_id: RunId, session: SessionDep) -> RunLog:
    """The last lines the run logged (the worker keeps the tail, about 20,000 characters)."""
    log = session.execute(select(Run.log).where(Run.id == run_id)).scalar_one_or_none()
    if log is None:
        get_run(session, run_id)  # 404 for an unknown run
    return RunLog(run_id=run_id, log=log or "")


@router.get("/{run_id}/artifacts", response_model=list[ArtifactOut])
def run_artifacts(run_id: RunId, session: SessionDep) -> list[ArtifactOut]:
    """Files of the run's current attempt, oldest first."""
    run = get_run(session, run_id)
    artifacts = session.scalars(
        select(Artifact)
        .where(Artifact.run_id == run.id, Artifact.attempt == run.attempt)
        .order_by(Artifact.id)
    )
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
        for artifact in artifacts
    ]


@router.get(
    "/{run_id}/artifacts/{artifact_id}",
    response_class=FileResponse,
    responses={200: {"content": {"application/octet-stream": {}}, "description": "The file."}},
)
def download_artifact(
    run_id: RunId, artifact_id: ArtifactId, session: SessionDep, settings: SettingsDep
) -> FileResponse:
    artifact = session.get(Artifact, artifact_id)
    if artifact is None or artifact.run_id != run_id:
        raise HTTPException(404, f"run {run_id} has no artifact {artifact_id}")
    data_dir = settings.data_dir.resolve()
    path = (data_dir / artifact.path).resolve()
    if data_dir not in path.parents or not path.is_file():  # never serve outside the data dir
        raise HTTPException(404, f"the file of artifact {artifact_id} is missing")
    suffix = _UNSAFE_SUFFIX_CHARS.sub("", Path(artifact.path).suffix)[:MAX_SUFFIX_CHARS] or ".bin"
    name = safe_filename(f"run-{run_id}-{artifact.kind}-{Path(artifact.path).stem}", suffix)
    return FileResponse(path, media_type="application/octet-stream", filename=name)

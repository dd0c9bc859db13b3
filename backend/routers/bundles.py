"""Bundles over HTTP: ``GET /api/export`` (finished runs as one ``.tar.gz``) and ``POST
/api/import`` (the archive as the raw request body). ``db.bundles`` does the work; this module
shapes its errors: 404 unknown runs or sweep, 409 unfinished runs (export) or a file in the way
(import), 422 an invalid bundle (its member and field as the error's location), 413 a bundle
over ``EMPC_API_BUNDLE_MAX_BYTES``.

``BundleUploadLimit`` gives ``POST /api/import`` that limit instead of the general
``EMPC_MAX_BODY_BYTES`` one (``backend.app`` adds it right after ``BodySizeLimit``, so that it
wraps it).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import FileResponse
from pydantic import BaseModel, Field
from starlette.background import BackgroundTask
from starlette.concurrency import run_in_threadpool
from starlette.types import ASGIApp, Receive, Scope, Send

from backend.body_limit import BodySizeLimit
from backend.dependencies import TOKEN_REQUIRED, EngineDep, SessionDep, SettingsDep
from backend.errors import InvalidRequest, error_item
from backend.routers.compare import parse_ids
from backend.run_selection import SELECTION_PARAMETER, SweepSelection, run_selection
from backend.schemas import error_responses
from db.bundles import BundleError, BundleTooLarge, export_bundle, import_bundle

router = APIRouter(tags=["bundles"])

IMPORT_PATH = "/api/import"
BUNDLE_MEDIA_TYPE = "application/gzip"
FLAGS = ("without_files", "skip_unfinished")  # query flags besides the selection


BINARY = {"schema": {"type": "string", "format": "binary"}}


@router.get(
    "/api/export",
    response_class=FileResponse,
    responses={
        200: {"content": {BUNDLE_MEDIA_TYPE: BINARY}, "description": "The bundle (.tar.gz)."},
        **error_responses(404, 409, 422),
    },
    openapi_extra={"parameters": [SELECTION_PARAMETER]},
)
def export(
    request: Request,
    session: SessionDep,
    settings: SettingsDep,
    without_files: Annotated[
        bool, Query(description="Leave the checkpoint files out (rows and results only).")
    ] = False,
    skip_unfinished: Annotated[
        bool, Query(description="Leave queued and running runs out instead of answering 409.")
    ] = False,
) -> FileResponse:
    """Finished runs (the listed ones, or a sweep's) with everything stored about them, their
    sweeps and (unless ``without_files``) their checkpoint files, as one ``.tar.gz`` bundle for
    ``POST /api/import`` or ``empc import``. 409 names the runs that are not finished (unless
    ``skip_unfinished``: then the manifest lists them as skipped)."""
    selection = run_selection(request, FLAGS)
    if isinstance(selection, SweepSelection):
        selected: dict[str, Any] = {"sweep_id": selection.sweep_id}
        filename = f"sweep-{selection.sweep_id}.tar.gz"
    else:
        selected = {"run_ids": parse_ids(selection.ids)}
        ids = selected["run_ids"]
        filename = f"runs-{ids[0]}.tar.gz" if len(ids) == 1 else f"runs-{ids[0]}-{ids[-1]}.tar.gz"
    handle = tempfile.NamedTemporaryFile(prefix="empc-export-", suffix=".tar.gz", delete=False)  # noqa: SIM115
    path = Path(handle.name)
    try:
        with handle:
            export_bundle(
                session,
                handle,
                settings.data_dir,
                with_files=not without_files,
                skip_unfinished=skip_unfinished,
                **selected,
            )
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    return FileResponse(
        path,
        media_type=BUNDLE_MEDIA_TYPE,
        filename=filename,
        background=BackgroundTask(path.unlink, missing_ok=True),
    )


class ImportOut(BaseModel):
    runs_imported: list[int] = Field(description="Ids of the runs the bundle added.")
    runs_present: list[int] = Field(
        description="Ids of the bundle's runs this database held already (same uuid): kept as "
        "they were."
    )
    sweeps_created: list[int]
    sweeps_matched: list[int] = Field(description="Sweeps of the same uuid that existed.")
    run_ids: dict[str, int] = Field(description="The bundle's run id -> the run's id here.")
    sweep_ids: dict[str, int] = Field(description="The bundle's sweep id -> the sweep's id here.")
    files_written: int
    artifacts_without_file: int = Field(
        description="Artifact rows imported without their file (a bundle made without files)."
    )
    schema_version: str


@router.post(
    IMPORT_PATH,
    response_model=ImportOut,
    dependencies=TOKEN_REQUIRED,
    responses={
        **error_responses(409, 413, 422),
    },
    openapi_extra={
        "requestBody": {
            "required": True,
            "description": "The bundle: a .tar.gz from GET /api/export or empc export, as the "
            "raw body (any content type, e.g. application/gzip).",
            "content": {"application/octet-stream": BINARY},
        }
    },
)
async def import_(request: Request, engine: EngineDep, settings: SettingsDep) -> ImportOut:
    """Import a bundle: validated completely first (manifest, schema version, every checksum,
    every member path), then written in one transaction, ids remapped. Runs and sweeps whose
    uuid this database holds are not imported again, so importing twice adds nothing."""
    limit = settings.api_bundle_max_bytes
    fd, name = tempfile.mkstemp(prefix="empc-upload-", suffix=".tar.gz")
    path = Path(name)
    try:
        size = 0
        with os.fdopen(fd, "wb") as upload:
            async for chunk in request.stream():
                size += len(chunk)
                if size > limit:
                    raise HTTPException(413, f"the bundle is larger than {limit} bytes")
                upload.write(chunk)
        try:
            summary = await run_in_threadpool(
                import_bundle, engine, path, settings.data_dir, max_bytes=limit
            )
        except BundleTooLarge as error:
            raise HTTPException(413, str(error)) from None
        except BundleError as error:
            where: list[str | int] = ["body"]
            if error.member is not None:
                where.append(error.member)
            where.extend(error.field)
            raise InvalidRequest([error_item(where, error.reason, "bundle")]) from None
    finally:
        with contextlib.suppress(OSError):
            path.unlink()
    return ImportOut(**summary.as_dict())


class BundleUploadLimit:
    """``POST /api/import`` bodies get ``max_body_bytes`` (``EMPC_API_BUNDLE_MAX_BYTES``) instead
    of the general limit; everything else goes through the ``BodySizeLimit`` this wraps."""

    def __init__(self, app: ASGIApp, max_body_bytes: int) -> None:
        if not isinstance(app, BodySizeLimit):
            raise TypeError("BundleUploadLimit must be added right after BodySizeLimit")
        self.general = app
        self.upload = BodySizeLimit(app.app, max_body_bytes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope.get("path") == IMPORT_PATH:
            await self.upload(scope, receive, send)
        else:
            await self.general(scope, receive, send)

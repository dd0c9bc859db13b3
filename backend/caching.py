"""Conditional requests on a run's data: a strong ETag once the run finished, never stale.

Every response of a run's data (``GET /api/runs/{id}``, ``/episodes``, ``/trace``, ``/log``,
``/artifacts``, an artifact's file) says ``Cache-Control: no-cache``: a browser may keep it but
asks again each time. A finished run's data also carries a strong ``ETag`` derived from the
run's id, created_at, attempt, last write and what users label it with (name, tags, notes: an
edit changes the tag) (``db.queries.RunVersion``; the URL tells the query apart), and a
request whose ``If-None-Match`` names it is answered ``304 Not Modified`` without reading or
encoding the data. A queued or running run's data has no ETag: it is sent in full
every time, so it is never served stale.

The version is read before the data (``RunCaching.revalidate`` comes first in a route), so a
response can only ever be labelled with an older version than its body, whose tag no later
request matches: a run that finishes or is retried in between is sent in full the next time,
never answered 304 with old data. Gzip responses get their own tag (``backend.compression``);
routes only see the identity one.
"""

from __future__ import annotations

import hashlib
import json
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request, Response
from sqlalchemy.orm import Session

from backend.dependencies import SessionDep
from db import queries
from db.queries import RunVersion

CACHE_CONTROL = "no-cache"
# Part of every tag: bump it when a finished run's responses change for the same stored data
# (a new field, another downsampling), so browsers do not keep the old body.
ETAG_REVISION = "2"  # 2: runs carry notes and uuid
ETAG_DIGEST_CHARS = 20

NOT_MODIFIED: dict[int | str, dict[str, Any]] = {
    304: {
        "description": "Not modified: the run has finished and `If-None-Match` names the "
        "`ETag` of this response (sent with every response of a finished run's data)."
    }
}


def run_etag(version: RunVersion) -> str | None:
    """The strong ETag of a finished run's data, or None while the run can still change."""
    if not version.is_finished:
        return None
    created = version.created_at.isoformat()
    finished = version.finished_at.isoformat() if version.finished_at else ""
    # What users label the run with, as one JSON text: free text cannot blur the parts' borders.
    labels = json.dumps([version.name, version.tags, version.notes or ""], ensure_ascii=False)
    text = "|".join(
        str(part)
        for part in (
            ETAG_REVISION, version.id, created, version.attempt, version.status, finished,
            version.priority, version.source_run_id, version.sweep_id, labels,
        )
    )  # fmt: skip
    digest = hashlib.sha256(text.encode()).hexdigest()[:ETAG_DIGEST_CHARS]
    return f'"run{version.id}.{version.attempt}.{digest}"'


def etag_matches(if_none_match: str | None, etag: str) -> bool:
    """``If-None-Match``'s weak comparison (RFC 9110 13.1.2): ``*`` or any listed tag, W/ aside."""
    if not if_none_match:
        return False
    if if_none_match.strip() == "*":
        return True
    opaque = etag.removeprefix("W/")
    return any(tag.strip().removeprefix("W/") == opaque for tag in if_none_match.split(","))


class RunCaching:
    """A request's conditional handling of one run's data (the ``RunCachingDep`` dependency).

    ``revalidate(run_id)`` first thing in the route, once FastAPI validated the parameters (a
    bad query stays a 422): it reads the run's version (``RunNotFound``: 404), puts the cache
    headers on the answer and raises a 304 when the client already has this version.
    """

    def __init__(self, session: Session, request: Request, response: Response) -> None:
        self._session = session
        self._if_none_match = request.headers.get("if-none-match")
        self._response = response
        self.etag: str | None = None

    @property
    def headers(self) -> dict[str, str]:
        """The cache headers; a route returning its own Response (a file) adds them itself."""
        if self.etag is None:
            return {"Cache-Control": CACHE_CONTROL}
        return {"Cache-Control": CACHE_CONTROL, "ETag": self.etag}

    def revalidate(self, run_id: int) -> None:
        self.etag = run_etag(queries.run_version(self._session, run_id))
        self._response.headers.update(self.headers)
        if self.etag is not None and etag_matches(self._if_none_match, self.etag):
            raise HTTPException(304, headers=self.headers)


def run_caching(request: Request, response: Response, session: SessionDep) -> RunCaching:
    return RunCaching(session, request, response)


RunCachingDep = Annotated[RunCaching, Depends(run_caching)]

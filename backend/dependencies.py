"""Typed FastAPI dependencies: settings, engine, a read session per request, the token check."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Path, Request
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from backend.security import check_bearer_token
from backend.settings import ServerSettings
from backend.trace_cache import TraceCache
from backend.values import MAX_ID
from db.engine import read_session


def get_settings(request: Request) -> ServerSettings:
    settings: ServerSettings = request.app.state.settings
    return settings


def get_engine(request: Request) -> Engine:
    engine: Engine = request.app.state.engine
    return engine


def get_db(engine: Annotated[Engine, Depends(get_engine)]) -> Iterator[Session]:
    """A read-only session for the request (writes go through ``db.queue`` functions)."""
    with read_session(engine) as session:
        yield session


def get_trace_cache(request: Request) -> TraceCache:
    cache: TraceCache = request.app.state.trace_cache
    return cache


def require_token(
    request: Request, settings: Annotated[ServerSettings, Depends(get_settings)]
) -> None:
    """The bearer token check of mutating routes (``backend.openapi`` declares the scheme)."""
    check_bearer_token(request, settings.api_token)


SettingsDep = Annotated[ServerSettings, Depends(get_settings)]
EngineDep = Annotated[Engine, Depends(get_engine)]
SessionDep = Annotated[Session, Depends(get_db)]
TraceCacheDep = Annotated[TraceCache, Depends(get_trace_cache)]
RunId = Annotated[int, Path(ge=1, le=MAX_ID, description="Run id.")]
SweepId = Annotated[int, Path(ge=1, le=MAX_ID, description="Sweep id.")]
ArtifactId = Annotated[int, Path(ge=1, le=MAX_ID, description="Artifact id.")]
# Mutating routes list this in ``dependencies=[...]``.
TOKEN_REQUIRED = [Depends(require_token)]

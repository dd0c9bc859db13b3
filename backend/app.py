"""The FastAPI application factory.

``create_app()`` wires settings, the database engine, middleware (Host and Origin check, body
limit, gzip compression, optional CORS), error handlers, the routers, the OpenAPI document (``backend.openapi``) and the
static files. It never migrates the schema: ``empc serve`` does that once before the server
starts.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from sqlalchemy import Engine, event

from backend.body_limit import BodySizeLimit
from backend.compression import Compression
from backend.errors import install_error_handlers
from backend.openapi import install_openapi
from backend.routers import (
    algorithms,
    bundles,
    compare,
    evaluations,
    exports,
    health,
    limits,
    paper,
    published,
    reproduce,
    run_data,
    run_files,
    runs,
    studies,
    sweeps,
)
from backend.security import HostOriginCheck, allowed_host_names
from backend.settings import ServerSettings, get_server_settings
from backend.static_files import mount_static
from backend.trace_cache import TraceCache
from db.engine import is_sqlite, make_engine

API_TITLE = "eMPC dashboard API"
API_VERSION = "1"


def create_app(
    settings: ServerSettings | None = None,
    engine: Engine | None = None,
    bind_host: str | None = None,
) -> FastAPI:
    """A configured app; ``engine`` defaults to one for ``settings.resolved_database_url``.

    ``bind_host``: the interface ``empc serve --host`` listens on, served besides the loopback
    names and ``EMPC_ALLOWED_HOSTS`` (``backend.security.HostOriginCheck``).
    """
    settings = settings or get_server_settings()
    owns_engine = engine is None
    engine = engine or make_engine(settings.resolved_database_url)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        yield
        if owns_engine:
            engine.dispose()

    if is_sqlite(engine):
        _limit_lock_wait(engine, settings.api_busy_timeout_ms)

    app = FastAPI(title=API_TITLE, version=API_VERSION, lifespan=lifespan)
    app.state.settings = settings
    app.state.engine = engine
    app.state.trace_cache = TraceCache(settings.trace_cache_mb * 2**20)

    install_error_handlers(app, settings.retry_after_s)
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["Authorization", "Content-Type"],
        )
    # Compresses what the app and CORS send (never server-sent events: backend.compression).
    app.add_middleware(Compression)
    # Added last, so it runs first: an oversized body is refused before anything reads it.
    app.add_middleware(BodySizeLimit, max_body_bytes=settings.max_body_bytes)
    # Wraps BodySizeLimit: POST /api/import gets EMPC_API_BUNDLE_MAX_BYTES instead.
    app.add_middleware(bundles.BundleUploadLimit, max_body_bytes=settings.api_bundle_max_bytes)
    # Outermost: a request for a foreign Host (DNS rebinding) or a write from a foreign Origin
    # is refused before anything else runs, on every path (API, event streams, static files).
    app.add_middleware(
        HostOriginCheck,
        allowed_hosts=allowed_host_names(settings.allowed_hosts, bind_host),
        cors_origins=settings.cors_origins,
    )

    # CSV routes first: "/api/runs.csv" must not be taken for a run id.
    for module in (
        exports, runs, run_data, run_files, evaluations, sweeps, studies, reproduce, published, compare,
        algorithms, limits, paper, health, bundles,
    ):  # fmt: skip
        app.include_router(module.router)
    install_openapi(app, token_required=bool(settings.api_token))
    mount_static(app, settings.frontend_dir)
    return app


def _limit_lock_wait(engine: Engine, busy_timeout_ms: int) -> None:
    """API connections wait for SQLite's lock at most ``busy_timeout_ms`` (then 503).

    Registered after ``db.engine``'s own connect hook, so this PRAGMA wins for new connections.
    """

    @event.listens_for(engine, "connect")
    def _set_busy_timeout(dbapi_connection: Any, _record: Any) -> None:
        cursor = dbapi_connection.cursor()
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        cursor.close()

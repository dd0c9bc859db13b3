"""Every error response, decided here once: which exception becomes which status code and body.

- 422 ``{"detail": [{"field", "loc", "msg", "type"}]}``: the request does not match the OpenAPI
  document (FastAPI's validation, or ``InvalidRequest`` for checks made after it). ``loc`` is
  pydantic's location, prefixed with where it was (``body``, ``query``, ``path``); ``field`` the
  same without that prefix, dotted.
- 404 (``db.errors.NotFound``) and 409 (``db.errors.Conflict``, ``StateConflict``): well-formed
  requests about rows that do not exist, or that the stored state does not allow.
- 403 (``OverLimit``): a server-configured limit refuses the request.
- 405 with the ``Allow`` header of every method of the path.
- 503 with ``Retry-After`` when the database is unavailable: a locked SQLite file, a dropped
  PostgreSQL connection or an exhausted pool are conditions the client should retry, not server
  bugs; they never surface as 500.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.routing import iter_route_contexts
from pydantic import ValidationError
from sqlalchemy import exc as sa_exc
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from backend.json_safety import finite_or_none
from db.errors import Conflict, NotFound

logger = logging.getLogger(__name__)

# Exceptions meaning "the database cannot serve this request right now".
UNAVAILABLE_ERRORS: tuple[type[Exception], ...] = (
    sa_exc.OperationalError,  # "database is locked", connection refused, server closed
    sa_exc.InterfaceError,
    sa_exc.TimeoutError,  # connection pool exhausted
    sa_exc.DisconnectionError,
)
# Plain DatabaseError ("file is not a database") is unavailability too; its subclasses
# IntegrityError, DataError and ProgrammingError are bugs and stay 500s.
_BUG_ERRORS = (sa_exc.IntegrityError, sa_exc.DataError, sa_exc.ProgrammingError)
# Locations FastAPI prefixes to every error; the field path is what follows.
SOURCES = frozenset({"body", "query", "path", "header", "cookie"})

Location = Sequence[str | int]
ErrorItem = dict[str, Any]


class InvalidRequest(Exception):
    """422: the request breaks a rule of the OpenAPI document that FastAPI does not check itself."""

    def __init__(self, errors: list[ErrorItem]) -> None:
        super().__init__(errors[0]["msg"] if errors else "invalid request")
        self.errors = errors


class StateConflict(Conflict):
    """409 with field errors: valid values that the stored run they apply to cannot take (e.g.
    overrides that do not fit the cloned or re-evaluated run's config)."""

    def __init__(self, errors: list[ErrorItem]) -> None:
        super().__init__(errors[0]["msg"] if errors else "conflict")
        self.errors = errors


class OverLimit(Exception):
    """403: a limit of the server's settings refuses the request (the message names it)."""


def field_name(loc: Location) -> str:
    """Dotted field path of an error location, without the source prefix."""
    parts = [str(part) for part in loc]
    if parts and parts[0] in SOURCES:
        parts = parts[1:]
    return ".".join(parts) or "body"


def error_item(loc: Location, message: str, kind: str = "value_error") -> ErrorItem:
    """One entry of a 422's ``detail``."""
    clean = [part if isinstance(part, int) else str(part) for part in loc]
    return {"field": field_name(clean), "loc": clean, "msg": message, "type": kind}


def _location(error: Any) -> list[str | int]:
    # pydantic names validator steps ("function-after[...]") and failed dict keys ("[key]")
    # in locations; they are not fields.
    return [
        part
        for part in error.get("loc", ())
        if isinstance(part, int) or not (str(part).startswith("function-") or part == "[key]")
    ]


def _message(error: Any) -> str:
    # A validator's ValueError: its own text, without pydantic's "Value error, " prefix.
    cause = (error.get("ctx") or {}).get("error")
    if error.get("type") == "value_error" and isinstance(cause, Exception):
        return str(cause)
    return str(error.get("msg", "invalid"))


def error_items(errors: Iterable[Any], prefix: Location = ()) -> list[ErrorItem]:
    """pydantic/FastAPI errors as ``detail`` entries, located under ``prefix``."""
    shaped = []
    for error in errors:
        loc: list[str | int] = [*prefix, *_location(error)]
        if error.get("type") == "json_invalid":  # FastAPI points at a character offset
            loc = [*prefix] or ["body"]
        shaped.append(error_item(loc, _message(error), str(error.get("type", "value_error"))))
    return shaped


def validation_error_items(error: ValidationError, prefix: Location = ()) -> list[ErrorItem]:
    return error_items(error.errors(), prefix)


def _json(status: int, content: Any, headers: dict[str, str] | None = None) -> JSONResponse:
    return JSONResponse(
        status_code=status, content=jsonable_encoder(finite_or_none(content)), headers=headers
    )


def _route_methods(request: Request) -> set[str]:
    """Every method some API route of the request's path answers (empty: no route has it)."""
    methods: set[str] = set()
    scope = {**request.scope, "method": "GET"}
    for route in iter_route_contexts(request.app.router.routes):
        route_methods = route.methods
        if route_methods is None:
            continue  # the static-files mount matches every path
        match, _ = route.matches(scope)
        if match != Match.NONE:
            methods |= set(route_methods)
    return methods


def install_error_handlers(app: FastAPI, retry_after_s: int) -> None:
    async def on_validation_error(_: Request, error: Exception) -> JSONResponse:
        assert isinstance(error, RequestValidationError)
        return _json(422, {"detail": error_items(error.errors())})

    async def on_invalid_request(_: Request, error: Exception) -> JSONResponse:
        assert isinstance(error, InvalidRequest)
        return _json(422, {"detail": error.errors})

    async def on_not_found(_: Request, error: Exception) -> JSONResponse:
        return _json(404, {"detail": str(error)})

    async def on_conflict(_: Request, error: Exception) -> JSONResponse:
        if isinstance(error, StateConflict):
            return _json(409, {"detail": error.errors})
        return _json(409, {"detail": str(error)})

    async def on_over_limit(_: Request, error: Exception) -> JSONResponse:
        return _json(403, {"detail": str(error)})

    async def on_http_error(request: Request, error: Exception) -> Response:
        assert isinstance(error, StarletteHTTPException)
        headers = dict(error.headers or {})
        status = error.status_code
        methods = _route_methods(request) if status in (404, 405) else set()
        if status == 404 and methods and request.method not in methods:
            # The frontend mount answered a path that the API has, for a method it lacks.
            status, error.detail = 405, "Method Not Allowed"
        if status == 405:
            headers["Allow"] = ", ".join(sorted(methods or {"GET", "HEAD"}))
        if status in (204, 304):
            return Response(status_code=status, headers=headers)
        return _json(status, {"detail": error.detail}, headers)

    async def on_database_unavailable(request: Request, error: Exception) -> JSONResponse:
        logger.warning("database unavailable on %s %s: %s", request.method, request.url.path, error)
        lines = str(getattr(error, "orig", None) or error).splitlines() or [type(error).__name__]
        reason = lines[0][:200]
        return _json(
            503,
            {"detail": f"database unavailable: {reason}"},
            {"Retry-After": str(retry_after_s)},
        )

    async def on_database_error(request: Request, error: Exception) -> Response:
        if isinstance(error, _BUG_ERRORS):
            logger.exception("database error on %s %s", request.method, request.url.path)
            return _json(500, {"detail": "internal database error"})
        return await on_database_unavailable(request, error)

    app.add_exception_handler(RequestValidationError, on_validation_error)
    app.add_exception_handler(InvalidRequest, on_invalid_request)
    app.add_exception_handler(NotFound, on_not_found)
    app.add_exception_handler(Conflict, on_conflict)
    app.add_exception_handler(OverLimit, on_over_limit)
    app.add_exception_handler(StarletteHTTPException, on_http_error)
    app.add_exception_handler(sa_exc.DatabaseError, on_database_error)
    for error_type in UNAVAILABLE_ERRORS:
        app.add_exception_handler(error_type, on_database_unavailable)

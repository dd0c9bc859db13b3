"""Error responses: 422 naming the field, 503 (with Retry-After) when the database is unavailable.

A locked SQLite file, a dropped PostgreSQL connection or an exhausted pool are conditions the
client should retry, not server bugs; they never surface as 500.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from sqlalchemy import exc as sa_exc

from backend.json_safety import finite_or_none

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
_SOURCE_PREFIXES = {"body", "query", "path", "header", "cookie"}
# Model-level messages of RunConfig name the nested field themselves ("hyperparameters.x: ...",
# "evaluation.action_selection: ...").
_FIELD_IN_MESSAGE = re.compile(
    r"^(?:Value error, )?((?:hyperparameters|evaluation|reevaluation)"
    r"(?:\.[A-Za-z0-9_]+|\[[0-9]+\])*):"
)
_PATH_PART = re.compile(r"[A-Za-z0-9_]+")


def field_name(loc: Sequence[Any]) -> str:
    """Dotted field path of a validation error location, without the source prefix."""
    parts = [str(part) for part in loc]
    if parts and parts[0] in _SOURCE_PREFIXES:
        parts = parts[1:]
    # pydantic adds "function-..." for validators and "[key]" for a dict key that failed
    parts = [p for p in parts if not p.startswith("function-") and p != "[key]"]
    return ".".join(parts) or "body"


def validation_errors(errors: Sequence[Any], prefix: Sequence[str] = ()) -> list[dict[str, Any]]:
    """pydantic/FastAPI errors reshaped as ``{field, loc, msg, type}`` (input left out)."""
    shaped = []
    for error in errors:
        loc = [*prefix, *error.get("loc", ())]
        message = str(error.get("msg", "invalid"))
        named = _FIELD_IN_MESSAGE.match(message)
        if named:  # a model-level error that names its field: point the location at it
            parts: list[Any] = [
                int(part) if part.isdigit() else part for part in _PATH_PART.findall(named.group(1))
            ]
            if loc and loc[-1] == parts[0]:
                parts = parts[1:]  # the location already ends at "hyperparameters"
            loc = [*loc, *parts]
            message = message[named.end() :].strip() or message
        if error.get("type") == "json_invalid":  # FastAPI points at a character offset
            loc = list(prefix) or ["body"]
        shaped.append(
            {
                "field": field_name(loc),
                "loc": [part if isinstance(part, int) else str(part) for part in loc],
                "msg": message,
                "type": str(error.get("type", "value_error")),
            }
        )
    return shaped


def unprocessable(errors: list[dict[str, Any]]) -> JSONResponse:
    return JSONResponse(
        status_code=422, content=jsonable_encoder(finite_or_none({"detail": errors}))
    )


def install_error_handlers(app: FastAPI, retry_after_s: int) -> None:
    async def on_validation_error(_: Request, error: Exception) -> JSONResponse:
        assert isinstance(error, RequestValidationError)
        return unprocessable(validation_errors(error.errors()))

    async def on_database_unavailable(request: Request, error: Exception) -> JSONResponse:
        logger.warning("database unavailable on %s %s: %s", request.method, request.url.path, error)
        lines = str(getattr(error, "orig", None) or error).splitlines() or [type(error).__name__]
        reason = lines[0][:200]
        return JSONResponse(
            status_code=503,
            content={"detail": f"database unavailable: {reason}"},
            headers={"Retry-After": str(retry_after_s)},
        )

    async def on_database_error(request: Request, error: Exception) -> Response:
        if isinstance(error, _BUG_ERRORS):
            logger.exception("database error on %s %s", request.method, request.url.path)
            return JSONResponse(status_code=500, content={"detail": "internal database error"})
        return await on_database_unavailable(request, error)

    app.add_exception_handler(RequestValidationError, on_validation_error)
    app.add_exception_handler(sa_exc.DatabaseError, on_database_error)
    for error_type in UNAVAILABLE_ERRORS:
        app.add_exception_handler(error_type, on_database_unavailable)

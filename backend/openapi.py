"""The OpenAPI document: FastAPI's, completed so that it is the exact contract of the server.

What FastAPI cannot see from a route's signature is added here, once, from what the route
depends on:

- every operation that reads the database answers 503 (with ``Retry-After``);
- every operation with a body answers 413 (over ``EMPC_MAX_BODY_BYTES``) and 400 (not UTF-8);
- 422 bodies are ``FieldErrors`` (``backend.errors``), not FastAPI's default shape;
- every operation answers 400 for a Host header the server does not answer, and every write
  403 for a browser's foreign ``Origin`` (``backend.security.HostOriginCheck``);
- mutating operations use the ``bearer`` security scheme (HTTP bearer): required, with 401,
  when the server has ``EMPC_API_TOKEN`` set; optional (``[{}, {"bearer": []}]``) when not,
  because the server then takes any request.

Each route declares its own 404/409/403 with ``backend.schemas.error_responses``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

from fastapi import FastAPI
from fastapi.dependencies.models import Dependant
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute, iter_route_contexts
from pydantic.json_schema import models_json_schema

from backend.dependencies import get_engine, require_token
from backend.schemas import ERROR_DESCRIPTIONS, FieldErrors, MessageError
from backend.security import HOST_REFUSED, ORIGIN_REFUSED, WRITE_METHODS

SECURITY_SCHEME = "bearer"
REF_TEMPLATE = "#/components/schemas/{model}"


def _calls(dependant: Dependant) -> Iterator[Callable[..., Any]]:
    for dependency in dependant.dependencies:
        if dependency.call is not None:
            yield dependency.call
        yield from _calls(dependency)


def _json(model: str) -> dict[str, Any]:
    return {"application/json": {"schema": {"$ref": REF_TEMPLATE.format(model=model)}}}


def _error(code: int, model: str = "MessageError", **extra: Any) -> dict[str, Any]:
    return {"description": ERROR_DESCRIPTIONS[code], "content": _json(model), **extra}


def _add_reason(responses: dict[str, Any], code: int, description: str) -> None:
    """Declare ``code`` with ``description``, or add it as one more reason for that code."""
    existing = responses.get(str(code))
    if existing is None:
        responses[str(code)] = {"description": description, "content": _json("MessageError")}
    else:
        existing["description"] = f"{existing['description']} Or: {description}"


def _header(description: str, schema: dict[str, Any]) -> dict[str, Any]:
    return {"description": description, "required": True, "schema": schema}


def build_openapi(app: FastAPI, *, token_required: bool) -> dict[str, Any]:
    schema = get_openapi(
        title=app.title,
        version=app.version,
        description=app.description,
        routes=app.routes,
    )
    components = schema.setdefault("components", {})
    schemas = components.setdefault("schemas", {})
    _, definitions = models_json_schema(
        [(FieldErrors, "validation"), (MessageError, "validation")], ref_template=REF_TEMPLATE
    )
    schemas.update(definitions.get("$defs", {}))
    for unused in ("HTTPValidationError", "ValidationError"):
        schemas.pop(unused, None)
    components["securitySchemes"] = {
        SECURITY_SCHEME: {
            "type": "http",
            "scheme": "bearer",
            "description": "EMPC_API_TOKEN, on POST, PATCH and DELETE; required only when the "
            "server has one set (GET /healthz says: auth_required).",
        }
    }
    for route in iter_route_contexts(app.routes):
        if not isinstance(route.original_route, APIRoute) or not route.include_in_schema:
            continue
        calls = set(_calls(route.dependant))
        for method in route.methods or ():
            operation = schema["paths"][route.path_format][method.lower()]
            responses = operation["responses"]
            if "422" in responses:
                responses["422"] = _error(422, "FieldErrors")
            if route.body_field is not None:
                responses.setdefault("400", _error(400))
                responses.setdefault("413", _error(413))
            _add_reason(responses, 400, HOST_REFUSED)
            if method in WRITE_METHODS:
                _add_reason(responses, 403, ORIGIN_REFUSED)
            if get_engine in calls:
                responses.setdefault(
                    "503",
                    _error(
                        503,
                        headers={"Retry-After": _header("Seconds to wait.", {"type": "integer"})},
                    ),
                )
            if require_token in calls:
                if token_required:
                    operation["security"] = [{SECURITY_SCHEME: []}]
                    responses.setdefault(
                        "401",
                        _error(
                            401,
                            headers={"WWW-Authenticate": _header("Bearer", {"type": "string"})},
                        ),
                    )
                else:
                    operation["security"] = [{}, {SECURITY_SCHEME: []}]
    return schema


def install_openapi(app: FastAPI, *, token_required: bool) -> None:
    """Serve ``build_openapi``'s document at /openapi.json (built once, on first request)."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = build_openapi(app, token_required=token_required)
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

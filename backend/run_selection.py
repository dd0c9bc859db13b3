"""A selection of runs in the query string: ``sweep_id=N`` (a sweep's runs) or ``ids=1,2,3``.

Shared by the endpoints that act on many runs at once (``GET /api/evaluation_episodes.csv``,
``GET /api/export``): one query parameter object in the OpenAPI document (form style, exploded:
its properties are the query keys) with one of two shapes, and one parser that says which key is
wrong.
"""

from __future__ import annotations

from collections.abc import Collection
from typing import Any

from fastapi import Request
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from backend.errors import InvalidRequest, error_item, validation_error_items
from backend.routers.compare import ids_pattern
from backend.values import MAX_ID

MAX_SELECTED_RUNS = 1000  # run ids one selection by ids takes


class SweepSelection(BaseModel):
    model_config = ConfigDict(extra="forbid", title="The runs of a sweep")

    sweep_id: int = Field(ge=1, le=MAX_ID, description="Every run of this sweep.")


class IdsSelection(BaseModel):
    model_config = ConfigDict(extra="forbid", title="Listed runs")

    ids: str = Field(
        max_length=MAX_SELECTED_RUNS * 11,
        pattern=ids_pattern(MAX_SELECTED_RUNS),
        description=f"Comma list of run ids (at most {MAX_SELECTED_RUNS}).",
    )


SELECTION_PARAMETER: dict[str, Any] = {
    "name": "selection",
    "in": "query",
    "required": True,
    "style": "form",
    "explode": True,
    "description": "Either sweep_id=N or ids=1,2,3 (not both).",
    "schema": {"oneOf": [SweepSelection.model_json_schema(), IdsSelection.model_json_schema()]},
}


def run_selection(
    request: Request, other_keys: Collection[str] = ()
) -> SweepSelection | IdsSelection:
    """The request's selection; ``other_keys`` are the endpoint's own query parameters."""
    values = {k: v for k, v in request.query_params.items() if k not in other_keys}
    if ("sweep_id" in values) == ("ids" in values):
        message = "give either sweep_id or ids (a comma list of run ids)"
        raise InvalidRequest([error_item(["query", "sweep_id"], message)])
    model: type[SweepSelection | IdsSelection] = (
        SweepSelection if "sweep_id" in values else IdsSelection
    )
    try:
        return model.model_validate(values)
    except ValidationError as error:
        raise InvalidRequest(validation_error_items(error, ("query",))) from None

"""Query parameters of the trace endpoints."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

DEFAULT_TRACE_POINTS = 2000
MIN_TRACE_POINTS = 10
MAX_TRACE_POINTS = 100_000
EPISODE_PATTERN = r"^(last|[0-9]{1,9})$"
FIELD_NAME = r"[A-Za-z0-9_]{1,64}"
FIELDS_PATTERN = rf"^{FIELD_NAME}(,{FIELD_NAME})*$"
Episode = Annotated[str, Field(pattern=EPISODE_PATTERN, description="'last' or an episode index.")]


class TraceQuery(BaseModel):
    model_config = ConfigDict(extra="forbid")

    episode: Episode = "last"
    max_points: Annotated[int, Field(ge=MIN_TRACE_POINTS, le=MAX_TRACE_POINTS)] = (
        DEFAULT_TRACE_POINTS
    )
    fields: Annotated[
        str | None,
        Field(
            max_length=1000,
            pattern=FIELDS_PATTERN,
            description="Comma list of trace fields (default all); a field the trace lacks is "
            "a 404 naming the ones it has.",
        ),
    ] = None


class TraceCsvQuery(BaseModel):
    model_config = ConfigDict(extra="forbid")

    episode: Episode = "last"


def parse_episode(value: str) -> int | None:
    return None if value == "last" else int(value)


def parse_fields(value: str | None) -> list[str] | None:
    return None if value is None else list(dict.fromkeys(value.split(",")))

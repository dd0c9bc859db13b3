"""Query parameters of the trace endpoints and the checks that name a bad one."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from backend.store import field_error

DEFAULT_TRACE_POINTS = 2000
MIN_TRACE_POINTS = 10
MAX_TRACE_POINTS = 100_000


class TraceQuery(BaseModel):
    model_config = ConfigDict(extra="forbid")

    episode: Annotated[
        str, Field(pattern=r"^(last|\d{1,9})$", description="'last' or an episode index.")
    ] = "last"
    max_points: Annotated[int, Field(ge=MIN_TRACE_POINTS, le=MAX_TRACE_POINTS)] = (
        DEFAULT_TRACE_POINTS
    )
    fields: Annotated[
        str | None, Field(max_length=1000, description="Comma list of trace fields; default all.")
    ] = None


class TraceCsvQuery(BaseModel):
    model_config = ConfigDict(extra="forbid")

    episode: Annotated[str, Field(pattern=r"^(last|\d{1,9})$")] = "last"


def parse_episode(value: str) -> int | None:
    return None if value == "last" else int(value)


def select_fields(arrays: dict[str, np.ndarray], requested: str | None) -> list[str]:
    """The requested field names in the trace's order (all of them when none are asked for)."""
    available = list(arrays)
    if not requested:
        return available
    names = [name.strip() for name in requested.split(",") if name.strip()]
    unknown = [name for name in names if name not in arrays]
    if unknown:
        raise field_error(
            "fields", f"unknown trace fields {unknown}; available: {', '.join(available)}"
        )
    if not names:
        raise field_error("fields", "no field named")
    return [name for name in available if name in names]

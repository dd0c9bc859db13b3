"""The query parameters shared by ``GET /api/runs`` and ``GET /api/runs.csv``."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, WithJsonSchema

from backend.values import MAX_ID, TEXT_PATTERN, SortKey, TagFilter
from db.queries import RUN_STATUSES, RunFilters
from worker.config.algorithms import ALGORITHM_NAMES

DEFAULT_PAGE_SIZE = 50
MAX_PAGE_SIZE = 500
MAX_CSV_ROWS = 100_000


def comma_list(names: tuple[str, ...]) -> Any:
    """A list of query values, each one of ``names`` or several joined by commas (``a,b``); the
    schema says exactly that (an enumeration, or a comma list of it)."""
    choice = "|".join(names)
    item_schema = {
        "anyOf": [
            {"type": "string", "enum": list(names)},
            {"type": "string", "pattern": f"^({choice})(,({choice}))+$"},
        ]
    }

    def check(values: list[str]) -> list[str]:
        parts = [part for value in values for part in value.split(",")]
        unknown = [part for part in parts if part not in names]
        if unknown:
            raise ValueError(f"unknown value {unknown[0]!r}; allowed: {', '.join(names)}")
        return parts

    return Annotated[
        list[Annotated[str, WithJsonSchema(item_schema)]],
        AfterValidator(check),
        Field(description="Repeatable; each value one of the enumeration or a comma list of it."),
    ]


class RunListQuery(BaseModel):
    model_config = ConfigDict(extra="forbid")

    status: comma_list(RUN_STATUSES) = Field(default_factory=list)  # type: ignore[valid-type]
    algorithm: comma_list(ALGORITHM_NAMES) = Field(default_factory=list)  # type: ignore[valid-type]
    sweep_id: Annotated[int | None, Field(ge=1, le=MAX_ID)] = None
    tag: Annotated[TagFilter | None, Field(description="Runs with this (whole) tag.")] = None
    rho_c: Annotated[float | None, Field(ge=0.0, le=1e3, allow_inf_nan=False)] = None
    q: Annotated[
        str | None, Field(max_length=200, pattern=TEXT_PATTERN, description="Text in the name.")
    ] = None
    notes: Annotated[
        str | None, Field(max_length=200, pattern=TEXT_PATTERN, description="Text in the notes.")
    ] = None
    sort: SortKey = "-id"
    limit: Annotated[int, Field(ge=1, le=MAX_PAGE_SIZE)] = DEFAULT_PAGE_SIZE
    offset: Annotated[int, Field(ge=0, le=MAX_ID)] = 0

    def filters(self) -> RunFilters:
        return RunFilters(
            statuses=self.status,
            algorithms=self.algorithm,
            sweep_id=self.sweep_id,
            tag=self.tag,
            rho_c=self.rho_c,
            text=self.q,
            notes=self.notes,
        )


class RunCsvQuery(RunListQuery):
    limit: Annotated[int, Field(ge=1, le=MAX_CSV_ROWS)] = MAX_CSV_ROWS

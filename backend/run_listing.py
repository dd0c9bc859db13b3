"""The query parameters shared by ``GET /api/runs`` and ``GET /api/runs.csv``."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

from backend.schemas import MAX_ID, TAG_MAX_CHARS
from backend.store import RUN_STATUSES, SORT_COLUMNS, RunFilters, split_list
from worker.hyperparams import ALGORITHM_NAMES

DEFAULT_PAGE_SIZE = 50
MAX_PAGE_SIZE = 500
SORT_PATTERN = "^-?(" + "|".join(SORT_COLUMNS) + ")$"


class RunListQuery(BaseModel):
    model_config = ConfigDict(extra="forbid")

    status: list[str] = Field(
        default_factory=list, description=f"Repeatable or comma list of {', '.join(RUN_STATUSES)}."
    )
    algorithm: list[str] = Field(default_factory=list, description="Repeatable or comma list.")
    sweep_id: Annotated[int | None, Field(ge=1, le=MAX_ID)] = None
    tag: Annotated[str | None, Field(min_length=1, max_length=TAG_MAX_CHARS)] = None
    rho_c: Annotated[float | None, Field(ge=0.0, le=1e3, allow_inf_nan=False)] = None
    q: Annotated[str | None, Field(max_length=200, description="Text in the name.")] = None
    sort: Annotated[
        str, Field(pattern=SORT_PATTERN, description="Column; '-' prefix: descending.")
    ] = "-id"
    limit: Annotated[int, Field(ge=1, le=MAX_PAGE_SIZE)] = DEFAULT_PAGE_SIZE
    offset: Annotated[int, Field(ge=0, le=MAX_ID)] = 0

    def filters(self) -> RunFilters:
        return RunFilters(
            statuses=split_list(self.status, RUN_STATUSES, "status"),
            algorithms=split_list(self.algorithm, ALGORITHM_NAMES, "algorithm"),
            sweep_id=self.sweep_id,
            tag=self.tag,
            rho_c=self.rho_c,
            text=self.q,
        )


MAX_CSV_ROWS = 100_000


class RunCsvQuery(RunListQuery):
    limit: Annotated[int, Field(ge=1, le=MAX_CSV_ROWS)] = MAX_CSV_ROWS

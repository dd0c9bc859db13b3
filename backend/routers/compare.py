"""``/api/compare``: summary rows, a Table-I-style matrix (method x rho_c) and the config
differences (also as ``/api/compare/config.csv``)."""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import StreamingResponse

from backend.comparison import compare_runs, config_diff
from backend.csv_export import csv_response
from backend.dependencies import SessionDep
from backend.schemas import CompareOut, error_responses
from db import queries

router = APIRouter(tags=["compare"])

MAX_COMPARE_RUNS = 200
ID_DIGITS = r"[1-9][0-9]{0,9}"  # an id above 2^31 - 1 is simply not found (404)


def ids_pattern(most: int) -> str:
    """A comma list of 1 to ``most`` run ids, no spaces."""
    return f"^{ID_DIGITS}(,{ID_DIGITS}){{0,{most - 1}}}$"


def ids_query(most: int) -> object:
    """The ``Query`` of a comma list of run ids."""
    return Query(
        max_length=most * 11,
        pattern=ids_pattern(most),
        description=f"Comma list of run ids, e.g. 4,7 (at most {most}; repeats count once).",
    )


CompareIds = Annotated[str, ids_query(MAX_COMPARE_RUNS)]


def parse_ids(ids: str) -> list[int]:
    """Unique ids in the order given."""
    return list(dict.fromkeys(int(part) for part in ids.split(",")))


@router.get("/api/compare", response_model=CompareOut, responses=error_responses(404))
def compare(session: SessionDep, ids: CompareIds) -> CompareOut:
    """The runs in the order given and one matrix cell per method and rho_c (404 names unknown
    ids)."""
    return compare_runs(queries.get_runs(session, parse_ids(ids)))


def config_cell(value: Any) -> Any:
    """A config value in the config diff CSV: numbers and text as they are, everything else
    (true/false, null, lists, objects) as its JSON text."""
    if isinstance(value, str) or (isinstance(value, int | float) and not isinstance(value, bool)):
        return value
    return json.dumps(value, separators=(",", ":"))


@router.get(
    "/api/compare/config.csv",
    response_class=StreamingResponse,
    responses={
        200: {"content": {"text/csv": {}}, "description": "A CSV attachment."},
        **error_responses(404),
    },
)
def compare_config_csv(session: SessionDep, ids: CompareIds) -> StreamingResponse:
    """The config keys whose values differ among the runs: one row per key (``key``, then one
    column ``run_<id>`` per run in the order given; an empty cell where a run's config lacks
    the key). Keys equal in every run are left out."""
    runs = queries.get_runs(session, parse_ids(ids))
    diff = config_diff(runs)
    header = ["key", *(f"run_{run_id}" for run_id in diff.run_ids)]
    rows = [
        [
            row.key,
            *(
                None if run_id in row.absent else config_cell(value)
                for run_id, value in zip(diff.run_ids, row.values, strict=True)
            ),
        ]
        for row in diff.differing
    ]
    return csv_response("compare-config", header, rows)

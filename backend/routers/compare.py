"""``/api/compare``: summary rows and a Table-I-style matrix (method x rho_c)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from backend.comparison import compare_runs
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

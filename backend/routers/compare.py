"""``/api/compare``: summary rows and a Table-I-style matrix (algorithm x rho_c)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from backend.dependencies import SessionDep
from backend.schemas import MAX_ID, CompareOut
from backend.store import compare_runs, field_error

router = APIRouter(tags=["compare"])

MAX_COMPARE_RUNS = 200
CompareIds = Annotated[
    str,
    Query(
        min_length=1,
        max_length=MAX_COMPARE_RUNS * 11,
        pattern=r"^\s*\d+(\s*,\s*\d+)*\s*,?\s*$",
        description=f"Comma list of run ids (at most {MAX_COMPARE_RUNS}).",
    ),
]


def parse_ids(ids: str) -> list[int]:
    """Unique ids in the order given."""
    values = [int(part) for part in ids.split(",") if part.strip()]
    if any(value < 1 or value > MAX_ID for value in values):
        raise field_error("ids", f"ids must be between 1 and {MAX_ID}")
    unique = list(dict.fromkeys(values))
    if len(unique) > MAX_COMPARE_RUNS:
        raise field_error("ids", f"at most {MAX_COMPARE_RUNS} runs can be compared")
    return unique


@router.get("/api/compare", response_model=CompareOut)
def compare(session: SessionDep, ids: CompareIds) -> CompareOut:
    return compare_runs(session, parse_ids(ids))

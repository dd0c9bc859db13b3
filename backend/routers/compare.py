"""``/api/compare``: summary rows and a Table-I-style matrix (algorithm x rho_c)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from backend.dependencies import SessionDep
from backend.schemas import MAX_ID, CompareOut
from backend.store import compare_runs, field_error

router = APIRouter(tags=["compare"])

MAX_COMPARE_RUNS = 200
IDS_PATTERN = r"^\s*\d+(\s*,\s*\d+)*\s*,?\s*$"
CompareIds = Annotated[
    str,
    Query(
        min_length=1,
        max_length=MAX_COMPARE_RUNS * 11,
        pattern=IDS_PATTERN,
        description=f"Comma list of run ids (at most {MAX_COMPARE_RUNS}).",
    ),
]


def parse_ids(ids: str, limit: int = MAX_COMPARE_RUNS) -> list[int]:
    """Unique ids in the order given (at most ``limit``)."""
    values = [int(part) for part in ids.split(",") if part.strip()]
    if any(value < 1 or value > MAX_ID for value in values):
        raise field_error("ids", f"ids must be between 1 and {MAX_ID}")
    unique = list(dict.fromkeys(values))
    if len(unique) > limit:
        raise field_error("ids", f"at most {limit} runs can be compared")
    return unique


@router.get("/api/compare", response_model=CompareOut)
def compare(session: SessionDep, ids: CompareIds) -> CompareOut:
    return compare_runs(session, parse_ids(ids))

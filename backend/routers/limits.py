"""``/api/limits``: the server's limits on what a request may ask for, so that the dashboard
checks the same bounds instead of copying them (``EMPC_MAX_SWEEP_RUNS`` is configurable)."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel, Field

from backend.dependencies import SettingsDep
from backend.values import NAME_MAX_CHARS
from db.models import NOTES_MAX_CHARS, PRIORITY_LIMIT
from worker.config import MAX_EVALUATION_STARTS
from worker.config.grids import RERUN_LABEL_MAX_CHARS
from worker.config.grids.planning import MAX_GRID_SEEDS

router = APIRouter(tags=["limits"])


class LimitsOut(BaseModel):
    max_sweep_runs: int = Field(
        description="Most runs one POST /api/sweeps or POST /api/reproduce may plan "
        "(EMPC_MAX_SWEEP_RUNS)."
    )
    max_grid_seeds: int = Field(description="Most seeds per learner cell of POST /api/reproduce.")
    rerun_label_max_chars: int = Field(description="Longest rerun label of POST /api/reproduce.")
    max_evaluation_starts: int = Field(
        description="Most validation or test starts of one evaluation."
    )
    priority_limit: int = Field(description="Queue priorities lie in [-limit, limit].")
    name_max_chars: int = Field(description="Longest run, sweep or study name.")
    notes_max_chars: int = Field(description="Longest notes of a run.")


@router.get("/api/limits", response_model=LimitsOut)
def limits(settings: SettingsDep) -> LimitsOut:
    """The bounds the API enforces, the configurable ones as this server is configured."""
    return LimitsOut(
        max_sweep_runs=settings.max_sweep_runs,
        max_grid_seeds=MAX_GRID_SEEDS,
        rerun_label_max_chars=RERUN_LABEL_MAX_CHARS,
        max_evaluation_starts=MAX_EVALUATION_STARTS,
        priority_limit=PRIORITY_LIMIT,
        name_max_chars=NAME_MAX_CHARS,
        notes_max_chars=NOTES_MAX_CHARS,
    )

"""How the client builds its queries and reads the server's answers: filters, id lists,
selections, error details, attachment names, the column orders of its DataFrames."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import httpx

EPISODE_COLUMNS = ["episode", "env_step", "train_return", "A_f", "E_mpc", "length"]
EVALUATION_COLUMNS = [
    "episode",
    "env_step",
    "eval_return",
    "cost",
    "A_f",
    "E_mpc",
    "mpc_solves",
    "mpc_time_s",
    "validation_cost",
    "has_trace",
]


def run_filters(
    status: str | Iterable[str] | None,
    algorithm: str | Iterable[str] | None,
    sweep_id: int | None,
    tag: str | None,
    rho_c: float | None,
    q: str | None,
    *,
    sort: str | None = None,
    notes: str | None = None,
) -> dict[str, Any]:
    """The query of ``GET /api/runs`` (and ``runs.csv``) from the given filters only."""
    params: dict[str, Any] = {
        "status": comma_list(status),
        "algorithm": comma_list(algorithm),
        "sweep_id": sweep_id,
        "tag": tag,
        "rho_c": rho_c,
        "q": q,
        "notes": notes,
        "sort": sort,
    }
    return {key: value for key, value in params.items() if value is not None}


def comma_list(value: str | Iterable[str] | None) -> str | None:
    if value is None or isinstance(value, str):
        return value
    return ",".join(value)


def id_list(ids: Iterable[int], argument: str) -> str:
    """Run ids as the API's comma list; none at all is a ``ValueError`` naming ``argument``."""
    listed = ",".join(str(int(i)) for i in ids)
    if not listed:
        raise ValueError(f"{argument}: give at least one run id")
    return listed


def selection(run_ids: Iterable[int] | None, sweep_id: int | None) -> dict[str, Any]:
    """The query of a selection of runs: ``ids=1,2,3`` or ``sweep_id=N``, exactly one."""
    if run_ids is not None and sweep_id is None:
        return {"ids": id_list(run_ids, "run_ids")}
    if sweep_id is not None and run_ids is None:
        return {"sweep_id": int(sweep_id)}
    raise ValueError("run_ids, sweep_id: give exactly one of them")


def detail(response: httpx.Response) -> Any:
    """The ``detail`` of an error body, or its text when it is not the API's JSON."""
    try:
        body = response.json()
    except ValueError:
        return response.text
    return body.get("detail", body) if isinstance(body, dict) else body


def attachment_suffix(disposition: str) -> str:
    """The suffix of the file name the server gives an artifact (``.zip``, ``.pt``, ``.npz``)."""
    name = disposition.rpartition("filename=")[2].strip('"; ')
    return Path(name).suffix if name else ""


def without(row: Mapping[str, Any], *keys: str) -> dict[str, Any]:
    return {key: value for key, value in row.items() if key not in keys}


def study_ended(study: Mapping[str, Any]) -> bool:
    """Completed, or stopped with no trial still running (its runs all ended)."""
    running = int(study["trial_counts"].get("running", 0))
    return study["status"] == "completed" or (study["status"] == "stopped" and not running)

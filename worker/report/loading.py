"""Files in and out: export a sweep's CSVs and run configs through the server's API, and
read the exported files back, typed."""

from __future__ import annotations

import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pandas as pd

from worker.config.grids.robust import ROBUST_RHO_C
from worker.config.sink import (
    SET_TEST,
    SUMMARY_KEYS,
)
from worker.report.methods import ARM_SAFE, ARMS, SUCCEEDED, methods_of

RUNS_CSV = "runs.csv"


EPISODES_CSV = "evaluation_episodes.csv"


# run id -> {"name", "sweep_id", "config", "guard_solves": {model: mean per test episode}} of the
# learner runs at ROBUST_RHO_C, from GET /api/runs/{id} (runs.csv has no config column)
RUN_CONFIGS_JSON = "run_configs.json"


# run id -> the solver build a run recorded (its evaluation's ``mpc_backend``, ``ipopt_backend``)
SOLVER_BUILDS_JSON = "solver_builds.json"


SOLVER_BUILD_KEYS = ("mpc_backend", "ipopt_backend")


BEST_TRIGGER_JSON = "best_trigger_rho_{rho_c:g}.json"  # the best learned configuration's RunConfig


FIGURE = "tradeoff.png"


RESULTS_SUBDIR = "results"  # beside the output: exported CSVs and the figure


DEFAULT_OUTPUT = Path("docs/results.md")


EXPORT_LIMIT = 100_000


RUN_NUMERIC = ("id", "rho_c", "seed", "total_steps", *SUMMARY_KEYS, "sweep_id")


RUN_TEXT = (
    "name",
    "algorithm",
    "method",
    "status",
    "action_selection",
    "tags",
    "created_at",
    "started_at",
    "finished_at",
)


EPISODE_NUMERIC = (
    "run_id",
    "attempt",
    "index",
    "return",
    "cost",
    "A_f",
    "E_mpc",
    "mpc_solves",
    "mpc_time_s",
    "length",
)


EPISODE_TEXT = ("model", "set", "outcome")


def _download(client: httpx.Client, path: str, params: Mapping[str, int]) -> pd.DataFrame:
    response = client.get(path, params=dict(params))
    response.raise_for_status()
    return pd.read_csv(io.BytesIO(response.content), dtype=str, keep_default_na=False)


def export_csvs(client: httpx.Client, sweeps: Sequence[int], directory: Path) -> tuple[Path, Path]:
    """Download runs.csv and evaluation_episodes.csv of ``sweeps`` (concatenated) into ``directory``.

    ``client`` has the server's base URL. Cells are copied as text, so the files hold exactly
    what the server sent. Also writes ``run_configs.json`` (``export_run_configs``) beside them,
    so that rendering needs the files only. Returns the paths of (runs.csv,
    evaluation_episodes.csv).
    """
    if not sweeps:
        raise ValueError("sweeps: give at least one sweep id")
    runs = [
        _download(client, "/api/runs.csv", {"sweep_id": sweep, "limit": EXPORT_LIMIT})
        for sweep in sweeps
    ]
    episodes = [
        _download(client, "/api/evaluation_episodes.csv", {"sweep_id": sweep}) for sweep in sweeps
    ]
    directory.mkdir(parents=True, exist_ok=True)
    paths = (directory / RUNS_CSV, directory / EPISODES_CSV)
    for frames, path in zip((runs, episodes), paths, strict=True):
        pd.concat(frames, ignore_index=True).to_csv(path, index=False)
    export_run_configs(client, load_runs(paths[0]), directory / RUN_CONFIGS_JSON)
    return paths


def config_run_ids(runs: pd.DataFrame) -> list[int]:
    """The runs whose configs the report needs: with a safe-arm run among ``runs``, every
    succeeded learner run (either arm) at ``ROBUST_RHO_C``, one of which may be the best learned
    configuration; none otherwise."""
    methods = methods_of(runs)
    arms = runs["method"].map(lambda m: methods[m].arm if m in methods else "")
    done = runs["status"] == SUCCEEDED
    if not (done & (arms == ARM_SAFE)).any():
        return []
    at_rho = runs["rho_c"].map(lambda r: any(math.isclose(r, x) for x in ROBUST_RHO_C))
    chosen = runs[done & arms.isin(ARMS) & at_rho]
    return sorted({int(i) for i in chosen["id"].dropna()})


def _test_guard_solves(evaluation: Any) -> dict[str, float]:
    """model -> mean guard-forced solves per test episode, from a run's ``evaluation`` JSON."""
    models = evaluation.get("models") if isinstance(evaluation, dict) else None
    found: dict[str, float] = {}
    for model, sets in (models or {}).items():
        value = (sets or {}).get(SET_TEST, {}).get("guard_solves")
        if isinstance(value, int | float) and math.isfinite(value):
            found[str(model)] = float(value)
    return found


def _solver_build(evaluation: Any) -> dict[str, str]:
    """The ``SOLVER_BUILD_KEYS`` a run's ``evaluation`` JSON records (empty: none recorded)."""
    if not isinstance(evaluation, dict):
        return {}
    return {key: str(evaluation[key]) for key in SOLVER_BUILD_KEYS if evaluation.get(key)}


def export_run_configs(client: httpx.Client, runs: pd.DataFrame, path: Path) -> Path:
    """Write ``run_configs.json``: for each run of ``config_run_ids`` (GET /api/runs/{id}) its
    name, sweep, config and test-start guard solves per model; ``{}`` without safe-arm runs, so
    no configs of an earlier export stay behind. Beside it, ``SOLVER_BUILDS_JSON``: every
    succeeded run's recorded solver build (the same GET, once per run)."""
    entries: dict[str, dict[str, Any]] = {}
    builds: dict[str, dict[str, str]] = {}
    wanted = set(config_run_ids(runs))
    succeeded = {int(i) for i in runs.loc[runs["status"] == SUCCEEDED, "id"].dropna()}
    for run_id in sorted(wanted | succeeded):
        response = client.get(f"/api/runs/{run_id}")
        response.raise_for_status()
        body = response.json()
        build = _solver_build(body.get("evaluation"))
        if build:
            builds[str(run_id)] = build
        if run_id in wanted:
            entries[str(run_id)] = {
                "name": body.get("name"),
                "sweep_id": body.get("sweep_id"),
                "config": body.get("config"),
                "guard_solves": _test_guard_solves(body.get("evaluation")),
            }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(entries, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    (path.parent / SOLVER_BUILDS_JSON).write_text(
        json.dumps(builds, indent=1, sort_keys=True) + "\n", encoding="utf-8"
    )
    return path


def load_solver_builds(path: Path) -> dict[int, dict[str, str]]:
    """``SOLVER_BUILDS_JSON`` by run id; empty when the file does not exist (older exports)."""
    if not path.exists():
        return {}
    raw = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: must be a JSON object of run id -> solver build")
    return {int(key): dict(value) for key, value in raw.items() if isinstance(value, dict)}


def load_run_configs(path: Path) -> dict[int, dict[str, Any]]:
    """``run_configs.json`` by run id; empty when the file does not exist."""
    if not path.exists():
        return {}
    raw = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: must be a JSON object of run id -> entry")
    return {int(key): value for key, value in raw.items() if isinstance(value, dict)}


def _typed(frame: pd.DataFrame, numeric: Iterable[str], text: Iterable[str]) -> pd.DataFrame:
    """``frame`` with every expected column present: numbers (NaN for NULL) and strings."""
    frame = frame.copy()
    for column in numeric:
        if column in frame:
            frame[column] = pd.to_numeric(frame[column], errors="coerce").astype(float)
        else:
            frame[column] = pd.Series(np.nan, index=frame.index, dtype=float)
    for column in text:
        frame[column] = frame[column].astype(str) if column in frame else ""
    return frame


def _method_from_name(name: str) -> str:
    """The method label of a planned name "<method label> rho_c=<rho_c> seed=<seed>"."""
    return name.split(" rho_c=", 1)[0]


def load_runs(path: Path) -> pd.DataFrame:
    """runs.csv, typed; ``method`` falls back to the planned name where the column is empty."""
    runs = _typed(pd.read_csv(path, dtype=str, keep_default_na=False), RUN_NUMERIC, RUN_TEXT)
    missing = runs["method"] == ""
    runs.loc[missing, "method"] = [_method_from_name(n) for n in runs.loc[missing, "name"]]
    return runs


def load_episodes(path: Path) -> pd.DataFrame:
    """evaluation_episodes.csv, typed, with only each run's latest attempt."""
    raw = pd.read_csv(path, dtype=str, keep_default_na=False) if path.exists() else pd.DataFrame()
    episodes = _typed(raw, EPISODE_NUMERIC, EPISODE_TEXT)
    episodes["attempt"] = episodes["attempt"].fillna(0.0)
    latest = episodes.groupby("run_id")["attempt"].transform("max")
    return episodes[episodes["attempt"] == latest].reset_index(drop=True)

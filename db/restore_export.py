"""Runs of a grid restored from its report's CSV export (``empc reproduce --restore-from DIR``,
``empc restore-published``, ``POST /api/published-results``).

``empc report`` writes ``runs.csv`` and ``evaluation_episodes.csv`` of the grids it reports into
``docs/results/``. When the database the grid ran in is gone, those files still hold every
number the report needs. This module matches their rows to the runs the grid's planner plans:

- a row is taken when it finished (succeeded, failed or cancelled: restored in that status, a
  succeeded row first where a name has several) and its name and tags are those of a planned run, and its
  algorithm, rho_c, seed and training steps agree with that run's config (any disagreement is an
  error naming the row: the export is of another version of the grid);
- the config is the planner's (``runs.csv`` has none), the summary and the evaluation episodes
  (the latest attempt's) are the export's; training curves, traces and checkpoints are not in the
  export and stay absent;
- where one name was exported from several sweeps (a name shared by two grids' exports of the
  same tags), the lowest old run id is taken, as the report counts it.

``db.restore.restore_runs`` writes the matches; re-planning the grid then queues only what the
export does not hold. ``restore_sweep`` is the one path every caller takes for one sweep, and
``restore_published`` restores a list of planned sweeps (the published recipe,
``worker.config.grids.published.PUBLISHED_RESULTS``) through it in order. This module is in
``db`` so that the backend reaches it too; the sweeps are planned by the caller
(``worker.config``), which ``db`` does not import.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Protocol

from sqlalchemy import Engine

from db.errors import NotFound
from db.models import SUMMARY_COLUMNS
from db.restore import RESTORABLE_STATUSES, RestoredEpisode, RestoredRun, restore_runs
from db.sweeps import PlannedCell, PlannedRunLike, cells_of

RUNS_CSV = "runs.csv"
EPISODES_CSV = "evaluation_episodes.csv"
RUN_CONFIGS_JSON = "run_configs.json"  # test-start guard solves per model, where exported
SUCCEEDED = "succeeded"
TAG_SEPARATOR = ";"
QUOTE = "'"  # the CSV export prefixes it to text a spreadsheet would read as a formula
RHO_C_REL_TOL = 1e-9


class ExportMismatch(ValueError):
    """A row of the export names a planned run but disagrees with its config."""


@dataclass
class RestoreSelection:
    """The planned runs found in an export, and what was left out and why."""

    runs: list[RestoredRun] = field(default_factory=list)
    not_exported: list[str] = field(default_factory=list)  # planned, no finished row
    duplicates: list[str] = field(default_factory=list)  # names exported more than once


def _text(cell: str) -> str:
    return cell[1:] if cell.startswith(QUOTE) else cell


def _number(cell: str) -> float | None:
    if cell == "":
        return None
    value = float(cell)
    return value if math.isfinite(value) else None


def _time(cell: str) -> datetime | None:
    if cell == "":
        return None
    moment = datetime.fromisoformat(cell.replace("Z", "+00:00"))
    return moment.astimezone(UTC).replace(tzinfo=None) if moment.tzinfo else moment


def _tags(cell: str) -> tuple[str, ...]:
    text = _text(cell)
    return tuple(sorted(tag for tag in text.split(TAG_SEPARATOR) if tag)) if text else ()


def _read(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file (an `empc report` export directory?)")
    # The csv module, not pandas: every cell stays text as written, and 47k rows read in a
    # fraction of a second (pandas' to_dict of them took seconds).
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def _check_row(row: Mapping[str, str], cell: PlannedCell, where: str) -> None:
    config = cell.config
    problems = []
    if row["algorithm"] != config["algorithm"]:
        problems.append(f"algorithm {row['algorithm']} != {config['algorithm']}")
    if not math.isclose(float(row["rho_c"]), float(config["rho_c"]), rel_tol=RHO_C_REL_TOL):
        problems.append(f"rho_c {row['rho_c']} != {config['rho_c']}")
    if int(row["seed"]) != int(config["seed"]):
        problems.append(f"seed {row['seed']} != {config['seed']}")
    if row.get("total_steps", "") not in ("", str(config["total_steps"])):
        problems.append(f"total_steps {row['total_steps']} != {config['total_steps']}")
    if problems:
        raise ExportMismatch(
            f"{where}: run {cell.name!r} differs from the plan: {'; '.join(problems)}"
        )


def _episodes(rows: Sequence[Mapping[str, str]]) -> list[RestoredEpisode]:
    last = max(int(row["attempt"]) for row in rows)
    latest = [row for row in rows if int(row["attempt"]) == last]
    return [
        RestoredEpisode(
            model=row["model"],
            set_name=row["set"],
            start_index=int(row["index"]),
            return_=float(row["return"]),
            cost=float(row["cost"]),
            A_f=float(row["A_f"]),
            E_mpc=float(row["E_mpc"]),
            mpc_solves=int(float(row["mpc_solves"])),
            mpc_time_s=float(row["mpc_time_s"]),
            length=int(row["length"]),
            outcome=row["outcome"],
        )
        for row in latest
    ]


def _evaluation(row: Mapping[str, str], configs_entry: Mapping[str, Any] | None) -> dict[str, Any]:
    """What the export knows of the final evaluation's JSON: the action selection, and the
    test-start guard solves per model where ``run_configs.json`` kept them."""
    evaluation: dict[str, Any] = {RESTORED_FROM_EXPORT: True}
    if row.get("action_selection"):
        evaluation["action_selection"] = row["action_selection"]
    solves = (configs_entry or {}).get("guard_solves") or {}
    if solves:
        evaluation["models"] = {
            model: {"test": {"guard_solves": value}} for model, value in solves.items()
        }
    return evaluation


RESTORED_FROM_EXPORT = "restored_from_export"  # marks an evaluation JSON rebuilt from the export


def _load_configs(directory: Path) -> dict[str, Any]:
    path = directory / RUN_CONFIGS_JSON
    if not path.exists():
        return {}
    raw = json.loads(path.read_text(encoding="utf-8"))
    return raw if isinstance(raw, dict) else {}


@dataclass(frozen=True)
class Export:
    """An export directory read once (restoring several sweeps of it reads it once)."""

    directory: Path
    runs: list[dict[str, str]]
    episodes_by_run: dict[str, list[dict[str, str]]]
    configs: dict[str, Any]


def read_export(directory: Path) -> Export:
    by_run: dict[str, list[dict[str, str]]] = {}
    for episode in _read(directory / EPISODES_CSV):
        by_run.setdefault(episode["run_id"], []).append(episode)
    return Export(directory, _read(directory / RUNS_CSV), by_run, _load_configs(directory))


def select_restorable(
    cells: Sequence[PlannedCell],
    directory: Path | Export,
    sweep_id: int | None = None,
) -> RestoreSelection:
    """The planned ``cells`` that the export in ``directory`` (or read already) holds as finished
    runs; ``sweep_id``: only the export's rows of that (old) sweep id, e.g. one of two sweeps of
    the same grid (a ``--rerun``), whose runs carry the same names."""
    export = directory if isinstance(directory, Export) else read_export(directory)
    directory, runs, by_run, configs = (
        export.directory,
        export.runs,
        export.episodes_by_run,
        export.configs,
    )
    finished = [row for row in runs if row["status"] in RESTORABLE_STATUSES]
    if sweep_id is not None:
        finished = [row for row in finished if row["sweep_id"] == str(sweep_id)]
        if not finished:
            raise ValueError(f"{directory / RUNS_CSV} has no finished run of sweep {sweep_id}")
    candidates: dict[tuple[str, tuple[str, ...]], list[dict[str, str]]] = {}
    for row in finished:
        candidates.setdefault((_text(row["name"]), _tags(row["tags"])), []).append(row)
    selection = RestoreSelection()
    for cell in cells:
        rows = candidates.get((cell.name, tuple(sorted(cell.tags))), [])
        if not rows:
            selection.not_exported.append(cell.name)
            continue
        if len(rows) > 1:
            selection.duplicates.append(cell.name)
        # A succeeded row wins over a failed or cancelled one of the same name; then the lowest id.
        row = min(rows, key=lambda r: (r["status"] != SUCCEEDED, int(r["id"])))
        where = f"{directory / RUNS_CSV} id {row['id']}"
        _check_row(row, cell, where)
        summary = {key: _number(row.get(key, "")) for key in SUMMARY_COLUMNS}
        selection.runs.append(
            RestoredRun(
                cell=cell,
                summary=summary,
                episodes=_episodes(by_run[row["id"]]) if row["id"] in by_run else [],
                created_at=_time(row.get("created_at", "")),
                started_at=_time(row.get("started_at", "")),
                finished_at=_time(row.get("finished_at", "")),
                evaluation=_evaluation(row, configs.get(row["id"])),
                source={"export": str(directory), "run_id": int(row["id"])},
                status=row["status"],
                error=_text(row.get("error", "")) or None,
            )
        )
    return selection


@dataclass(frozen=True)
class SweepRestore:
    """What restoring one planned sweep from an export did (``dry_run``: would do).

    ``sweep_id``: the sweep in this database (None on a dry run; 0 when nothing was restored
    into a sweep that does not exist); ``restored``: runs written now; ``already_present``: names
    the sweep held already (restoring twice adds nothing)."""

    sweep: str
    planned: int
    in_export: int
    not_in_export: int
    exported_twice: int
    sweep_id: int | None = None
    restored: int = 0
    already_present: int = 0
    dry_run: bool = False


def restore_sweep(
    engine: Engine,
    name: str,
    description: Mapping[str, Any],
    cells: Sequence[PlannedCell],
    directory: Path | Export,
    export_sweep_id: int | None = None,
    dry_run: bool = False,
) -> SweepRestore:
    """Restore the planned sweep ``name`` (its ``cells``) from the export in ``directory``;
    ``export_sweep_id``: only that old sweep's rows (``select_restorable``); ``dry_run``: count,
    write nothing."""
    selection = select_restorable(cells, directory, export_sweep_id)
    counted = SweepRestore(
        sweep=name,
        planned=len(cells),
        in_export=len(selection.runs),
        not_in_export=len(selection.not_exported),
        exported_twice=len(selection.duplicates),
        dry_run=dry_run,
    )
    if dry_run:
        return counted
    result = restore_runs(engine, name, description, selection.runs)
    return replace(
        counted,
        sweep_id=result.sweep_id,
        restored=len(result.restored),
        already_present=len(result.already_present),
    )


class PlannedRestore(Protocol):
    """One step of a restore recipe, planned: the sweep (as ``worker.config.grids.PlannedSweep``
    has it) and the export's old sweep id to take its rows from."""

    @property
    def name(self) -> str: ...
    @property
    def description(self) -> Mapping[str, Any]: ...
    @property
    def runs(self) -> Iterable[PlannedRunLike]: ...
    @property
    def export_sweep_id(self) -> int | None: ...


class PublishedResultsMissing(NotFound):
    """The published export is not where the settings say (or nowhere is set)."""


def published_results_dir(configured: Path | None) -> Path:
    """The published export's directory (``Settings.published_results_dir``); raises
    ``PublishedResultsMissing``, naming ``EMPC_PUBLISHED_RESULTS_DIR``, when it has no runs.csv."""
    if configured is None:
        raise PublishedResultsMissing(
            "no published results on this server: set EMPC_PUBLISHED_RESULTS_DIR to the "
            "export directory (the repo's docs/results)"
        )
    if not (configured / RUNS_CSV).is_file():
        raise PublishedResultsMissing(
            f"EMPC_PUBLISHED_RESULTS_DIR={configured}: no {RUNS_CSV} there (give the export "
            "directory, the repo's docs/results)"
        )
    return configured


def restore_published(
    engine: Engine,
    directory: Path,
    steps: Sequence[PlannedRestore],
    on_step: Callable[[int, PlannedRestore], None] | None = None,
    dry_run: bool = False,
) -> list[SweepRestore]:
    """Restore the planned sweeps ``steps`` from the export in ``directory``, in their order (so
    the new database numbers the sweeps as the export does); ``on_step(k, step)`` is called
    before step k (0-based) starts, for progress. Idempotent: a second call adds nothing."""
    export = read_export(directory)
    results = []
    for index, step in enumerate(steps):
        if on_step is not None:
            on_step(index, step)
        cells = cells_of(step.runs)
        results.append(
            restore_sweep(
                engine,
                step.name,
                step.description,
                cells,
                export,
                step.export_sweep_id,
                dry_run,
            )
        )
    return results

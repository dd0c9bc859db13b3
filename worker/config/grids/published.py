"""The published results: the recipe that restores the four sweeps of ``docs/results/``.

``docs/results/`` (``runs.csv``, ``evaluation_episodes.csv``, ``run_configs.json``) is the export
``docs/results.md`` is rendered from. ``PUBLISHED_RESULTS`` says, once, which grid each of its
sweeps is (grid, seeds, the configuration file of a one-configuration grid, the ``--rerun``
label) and which of the export's old sweep ids it takes its rows from, in the order of those
ids, so a new database numbers the sweeps as the export does. ``empc restore-published``,
``POST /api/published-results`` and the tests restore it with
``db.restore_export.restore_published(engine, directory, published_sweeps(directory))``; each
step is the same restore as ``empc reproduce --grid G --seeds N [--config F] [--rerun L]
--restore-from DIR --restore-sweep ID --restore-only``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from worker.config import RunConfig
from worker.config.grids import PlannedSweep, plan_sweep, rerun_sweep
from worker.config.grids.planning import PlannedRun


@dataclass(frozen=True)
class PublishedStep:
    """One sweep of the published export: how ``empc reproduce`` plans it, and its old id."""

    grid: str
    seeds: int
    export_sweep_id: int
    config_file: str | None = None  # a file of the export directory (a one-configuration grid)
    rerun: str | None = None
    budget: str = "paper"

    def command(self, directory: str = "docs/results") -> str:
        """The ``empc reproduce`` command line that restores this step alone."""
        parts = ["empc reproduce", f"--grid {self.grid}", f"--seeds {self.seeds}"]
        if self.config_file:
            parts.append(f"--config {directory}/{self.config_file}")
        if self.rerun:
            parts.append(f"--rerun {self.rerun}")
        parts += [f"--restore-from {directory}", f"--restore-sweep {self.export_sweep_id}"]
        return " ".join([*parts, "--restore-only"])


# In the order of the export's sweep ids (docs/results.md's completeness table).
PUBLISHED_RESULTS: tuple[PublishedStep, ...] = (
    PublishedStep("robust", seeds=5, export_sweep_id=1),
    PublishedStep("table1", seeds=3, export_sweep_id=2),
    PublishedStep("tradeoff", seeds=5, export_sweep_id=3, config_file="best_trigger_rho_0.01.json"),
    PublishedStep("table1", seeds=3, export_sweep_id=4, rerun="2026-12-22"),
)


@dataclass(frozen=True)
class PublishedSweep:
    """A step planned: the sweep (``PlannedSweep``'s name, description, runs) and the old id
    whose rows it takes (``db.restore_export.PlannedRestore``)."""

    name: str
    description: dict[str, Any]
    runs: list[PlannedRun]
    export_sweep_id: int


def _config(directory: Path, file_name: str) -> RunConfig:
    path = directory / file_name
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file (the published export's configuration)")
    return RunConfig.model_validate(json.loads(path.read_text(encoding="utf-8")))


def published_sweeps(
    directory: Path, steps: tuple[PublishedStep, ...] = PUBLISHED_RESULTS
) -> list[PublishedSweep]:
    """The recipe's sweeps planned, in its order (configuration files read from ``directory``)."""
    planned = []
    for step in steps:
        config = _config(directory, step.config_file) if step.config_file else None
        sweep: PlannedSweep = rerun_sweep(
            plan_sweep(step.grid, step.budget, step.seeds, config=config), step.rerun
        )
        planned.append(
            PublishedSweep(sweep.name, sweep.description, sweep.runs, step.export_sweep_id)
        )
    return planned

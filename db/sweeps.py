"""Idempotent sweeps: plan a named grid once, re-plan it to resume.

``ensure_sweep`` is what ``empc reproduce`` and the API's reproduce endpoint call: the first call
creates the sweep and queues every run; a later call with the same sweep name queues only the
runs that are missing (by run name) and requeues the failed and cancelled ones, so finished
runs are never redone and an interrupted grid picks up where it stopped. A plan with more cells
(more seeds) grows the sweep; its ``grid`` description is then the growing plan's.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import Engine, select

from db.engine import read_session, write_session
from db.models import Run, RunStatus, Sweep
from db.queue import _new_run, retry


@dataclass(frozen=True)
class PlannedCell:
    """One run of a planned sweep; ``name`` is unique within the sweep."""

    name: str
    config: Mapping[str, Any]
    tags: Sequence[str] = ()


@dataclass
class SweepPlan:
    sweep_id: int
    created: list[int] = field(default_factory=list)
    requeued: list[int] = field(default_factory=list)
    kept: list[int] = field(default_factory=list)

    @property
    def run_ids(self) -> list[int]:
        return sorted(self.created + self.requeued + self.kept)


def ensure_sweep(
    engine: Engine, name: str, grid: Mapping[str, Any], cells: Sequence[PlannedCell]
) -> SweepPlan:
    """Create sweep ``name`` with ``cells``, or bring an existing one up to ``cells``."""
    names = [cell.name for cell in cells]
    if len(set(names)) != len(names):
        raise ValueError("cells: run names must be unique within a sweep")
    with write_session(engine) as session:
        sweep = session.execute(select(Sweep).where(Sweep.name == name)).scalars().first()
        if sweep is None:
            sweep = Sweep(name=name, grid=dict(grid))
            session.add(sweep)
            session.flush()
        existing = {
            run.name: run
            for run in session.execute(select(Run).where(Run.sweep_id == sweep.id)).scalars()
        }
        plan = SweepPlan(sweep_id=sweep.id)
        to_retry: list[int] = []
        new_runs = []
        for cell in cells:
            run = existing.get(cell.name)
            if run is None:
                new_runs.append(_new_run(cell.config, cell.name, cell.tags, sweep.id, 3))
            elif run.status in (RunStatus.FAILED.value, RunStatus.CANCELLED.value):
                to_retry.append(run.id)
            else:
                plan.kept.append(run.id)
        session.add_all(new_runs)
        session.flush()
        plan.created = [run.id for run in new_runs]
        if new_runs:
            # The plan that added runs describes the sweep now (e.g. its larger seed count).
            sweep.grid = dict(grid)
    for run_id in to_retry:
        retry(engine, run_id)
        plan.requeued.append(run_id)
    return plan


def sweep_status(engine: Engine, sweep_id: int) -> dict[str, int]:
    """Run counts by status within a sweep (every status present)."""
    counts = {status.value: 0 for status in RunStatus}
    with read_session(engine) as session:
        for status in session.execute(select(Run.status).where(Run.sweep_id == sweep_id)).scalars():
            counts[status] += 1
    return counts

"""Idempotent sweeps: plan a named grid once, re-plan it to resume, or ask what a plan would do.

``ensure_sweep`` is what ``empc reproduce`` and ``POST /api/reproduce`` call: the first call
creates the sweep and queues every run; a later call with the same sweep name queues only the
runs that are missing (by run name) and requeues the failed and cancelled ones, so finished
runs are never redone and an interrupted grid picks up where it stopped. A plan with more cells
(more seeds) grows the sweep; its ``grid`` description is then the growing plan's. With
``dry_run=True`` the same classification is made and nothing is written.

Every cell carries a ``priority`` (workers claim higher first; the planners give each run its
expected seconds). Re-planning also gives the sweep's queued runs, and the failed and cancelled
ones it requeues, the plan's priorities: a grid queued before priorities existed (all 0) is
reordered by planning it again. Running and finished runs keep theirs.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, overload

from sqlalchemy import Engine, select, update
from sqlalchemy.orm import Session

from db import queue
from db.engine import read_session, write_session
from db.models import DEFAULT_PRIORITY, Run, RunStatus, Sweep
from db.queries import find_sweep, status_counts

# A planned cell whose run ended like this is queued again; any other run is kept.
REQUEUED_STATUSES: frozenset[str] = frozenset({RunStatus.FAILED.value, RunStatus.CANCELLED.value})


@dataclass(frozen=True)
class PlannedCell:
    """One run of a planned sweep; ``name`` is unique within the sweep. ``priority``: workers
    claim higher first (``db.queue.claim``)."""

    name: str
    config: Mapping[str, Any]
    tags: Sequence[str] = ()
    priority: int = DEFAULT_PRIORITY


class _JsonModel(Protocol):
    def model_dump(self, *, mode: str) -> dict[str, Any]: ...


class PlannedRunLike(Protocol):
    """What ``worker.config.grids.grid_runs`` plans: a name, a config model, tags, a priority."""

    @property
    def name(self) -> str: ...
    @property
    def config(self) -> _JsonModel: ...
    @property
    def tags(self) -> Sequence[str]: ...
    @property
    def priority(self) -> int: ...


def cells_of(planned: Iterable[PlannedRunLike]) -> list[PlannedCell]:
    """Planned runs (``worker.config.grids.PlannedRun``) as cells, their configs as stored JSON."""
    return [
        PlannedCell(p.name, p.config.model_dump(mode="json"), tuple(p.tags), p.priority)
        for p in planned
    ]


@dataclass
class SweepPreview:
    """What planning a sweep would do (``ensure_sweep(..., dry_run=True)``; nothing written).

    ``new``: the names of the cells the sweep lacks; ``requeued``: its failed or cancelled runs
    (queued again); ``kept``: its queued, running and succeeded runs (left as they are).
    ``sweep_id`` is None for a sweep that does not exist yet.
    """

    name: str
    sweep_id: int | None
    new: list[str] = field(default_factory=list)
    requeued: list[int] = field(default_factory=list)
    kept: list[int] = field(default_factory=list)

    @property
    def planned(self) -> int:
        return len(self.new) + len(self.requeued) + len(self.kept)


@dataclass
class SweepPlan(SweepPreview):
    """What planning a sweep did: ``created`` are the ids of the ``new`` cells' runs;
    ``reprioritised``: the queued or requeued runs whose priority changed to the plan's."""

    sweep_id: int = 0
    created: list[int] = field(default_factory=list)
    reprioritised: list[int] = field(default_factory=list)

    @property
    def run_ids(self) -> list[int]:
        return sorted(self.created + self.requeued + self.kept)


def _classify(
    session: Session, plan: SweepPreview, cells: Sequence[PlannedCell]
) -> list[PlannedCell]:
    """Fill ``plan.new``, ``plan.requeued`` and ``plan.kept``; return the cells it lacks."""
    existing: dict[str, tuple[int, str]] = {}
    if plan.sweep_id is not None:
        rows = session.execute(
            select(Run.name, Run.id, Run.status).where(Run.sweep_id == plan.sweep_id)
        )
        existing = {row.name: (row.id, row.status) for row in rows}
    missing = []
    for cell in cells:
        if cell.name not in existing:
            missing.append(cell)
            continue
        run_id, status = existing[cell.name]
        (plan.requeued if status in REQUEUED_STATUSES else plan.kept).append(run_id)
    plan.new = [cell.name for cell in missing]
    return missing


# A planned cell's run in one of these states takes the plan's priority when the plan runs again.
REPRIORITISED_STATUSES: frozenset[str] = REQUEUED_STATUSES | {RunStatus.QUEUED.value}


def _reprioritise(session: Session, sweep_id: int, cells: Sequence[PlannedCell]) -> list[int]:
    """Give the sweep's queued, failed and cancelled runs their cell's priority; their ids."""
    wanted = {cell.name: queue.check_priority(cell.priority) for cell in cells}
    rows = session.execute(
        select(Run.id, Run.name, Run.priority).where(
            Run.sweep_id == sweep_id, Run.status.in_(REPRIORITISED_STATUSES)
        )
    ).all()
    changes = [
        {"id": row.id, "priority": wanted[row.name]}
        for row in rows
        if row.name in wanted and row.priority != wanted[row.name]
    ]
    if changes:
        session.execute(update(Run), changes)  # by primary key, one statement
    return sorted(change["id"] for change in changes)


def _unique_names(cells: Sequence[PlannedCell]) -> None:
    names = [cell.name for cell in cells]
    if len(set(names)) != len(names):
        raise ValueError("cells: run names must be unique within a sweep")


@overload
def ensure_sweep(
    engine: Engine,
    name: str,
    grid: Mapping[str, Any],
    cells: Sequence[PlannedCell],
    *,
    dry_run: Literal[False] = False,
) -> SweepPlan: ...
@overload
def ensure_sweep(
    engine: Engine,
    name: str,
    grid: Mapping[str, Any],
    cells: Sequence[PlannedCell],
    *,
    dry_run: Literal[True],
) -> SweepPreview: ...
def ensure_sweep(
    engine: Engine,
    name: str,
    grid: Mapping[str, Any],
    cells: Sequence[PlannedCell],
    *,
    dry_run: bool = False,
) -> SweepPlan | SweepPreview:
    """Create sweep ``name`` with ``cells``, or bring an existing one up to ``cells``.

    ``dry_run``: classify the cells the same way (new, requeued, kept) and write nothing.
    """
    _unique_names(cells)
    if dry_run:
        with read_session(engine) as session:
            sweep = find_sweep(session, name)
            preview = SweepPreview(name, sweep.id if sweep else None)
            _classify(session, preview, cells)
        return preview
    with write_session(engine) as session:
        sweep = find_sweep(session, name)
        if sweep is None:
            sweep = Sweep(name=name, grid=dict(grid))
            session.add(sweep)
            session.flush()
        plan = SweepPlan(name, sweep.id)
        missing = _classify(session, plan, cells)
        plan.reprioritised = _reprioritise(session, sweep.id, cells)
        new_runs = [
            queue.new_run(
                cell.config,
                name=cell.name,
                tags=cell.tags,
                sweep_id=sweep.id,
                priority=cell.priority,
            )
            for cell in missing
        ]
        session.add_all(new_runs)
        session.flush()
        plan.created = [run.id for run in new_runs]
        if new_runs:
            # The plan that added runs describes the sweep now (e.g. its larger seed count).
            sweep.grid = dict(grid)
    for run_id in plan.requeued:
        queue.retry(engine, run_id)
    return plan


def sweep_status(engine: Engine, sweep_id: int) -> dict[str, int]:
    """Run counts by status within a sweep (``db.queries.status_counts`` in its own session)."""
    with read_session(engine) as session:
        return status_counts(session, sweep_id=sweep_id)

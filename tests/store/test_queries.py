"""The read layer (``db.queries``) the API and CLI read through, and the sweep planner
(``db.sweeps``), on SQLite and PostgreSQL: the functions production runs, tested directly."""

from __future__ import annotations

from collections.abc import Callable, Hashable
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import Engine, update

from db import queries, queue
from db.engine import read_session, write_session
from db.errors import (
    ArtifactNotFound,
    NotFound,
    RunNotFound,
    RunsNotFound,
    SweepNotFound,
    TraceFieldsNotFound,
    TraceNotFound,
)
from db.models import Run, RunStatus
from db.sweeps import PlannedCell, ensure_sweep, sweep_status
from worker.config import RunConfig

pytestmark = pytest.mark.timeout(60)


def config(seed: int = 0, algorithm: str = "always") -> dict:
    return RunConfig(algorithm=algorithm, seed=seed).model_dump(mode="json")


def test_run_lists_filter_sort_and_count(engine: Engine) -> None:
    names = ["beta", "Alpha", "gamma_1", "gamma 2"]
    ids = [queue.enqueue(engine, config(seed), name=name) for seed, name in enumerate(names)]
    queue.cancel(engine, ids[3])
    with read_session(engine) as session:
        by_name, total = queries.list_runs(session, sort="name")
        assert [run.name for run in by_name] == ["Alpha", "beta", "gamma 2", "gamma_1"]
        assert total == 4  # the name sort ignores case: "Alpha" before "beta"
        newest, _ = queries.list_runs(session)
        assert [run.id for run in newest] == ids[::-1]
        text = queries.RunFilters(text="MA_")
        assert [run.name for run in queries.list_runs(session, text)[0]] == ["gamma_1"]
        wildcard = queries.RunFilters(text="%")
        assert queries.list_runs(session, wildcard) == ([], 0)  # LIKE wildcards are literal
        queued = queries.RunFilters(statuses=["queued"])
        page, total = queries.list_runs(session, queued, sort="id", limit=1, offset=1)
        assert [run.id for run in page] == [ids[1]] and total == 3
        assert queries.list_runs(session, queued, offset=10) == ([], 3)  # past the end
        with pytest.raises(ValueError, match="sort"):
            queries.list_runs(session, sort="password")


def test_missing_rows_are_domain_errors(engine: Engine, tmp_path: Path) -> None:
    run_id = queue.enqueue(engine, config(), name="present")
    with read_session(engine) as session:
        with pytest.raises(RunNotFound, match="run 999 not found"):
            queries.get_run(session, 999)
        with pytest.raises(RunsNotFound, match="998, 999") as missing:
            queries.get_runs(session, [run_id, 998, 999])
        assert missing.value.run_ids == [998, 999]
        assert [run.id for run in queries.get_runs(session, [run_id, run_id])] == [run_id] * 2
        assert queries.existing_run_ids(session, [run_id]) == [run_id]
        with pytest.raises(RunsNotFound):
            queries.existing_run_ids(session, [run_id, 5])
        assert queries.run_log(session, run_id) == ""
        with pytest.raises(RunNotFound):
            queries.run_log(session, 999)
        with pytest.raises(SweepNotFound):
            queries.sweep_run_ids(session, 7)
        with pytest.raises(ArtifactNotFound):
            queries.artifact_file(session, run_id, 1, tmp_path)
        run = queries.get_run(session, run_id)
        with pytest.raises(TraceNotFound, match="any episode"):
            queries.load_trace(session, run)
        assert queries.get_trace(session, run_id) is None
    assert issubclass(RunNotFound, NotFound) and issubclass(RunNotFound, queue.QueueError)


class CountingCache:
    def __init__(self) -> None:
        self.entries: dict[Hashable, dict[str, np.ndarray]] = {}
        self.loads = 0

    def get_or_load(
        self, key: Hashable, load: Callable[[], dict[str, np.ndarray]]
    ) -> dict[str, np.ndarray]:
        if key not in self.entries:
            self.loads += 1
            self.entries[key] = load()
        return self.entries[key]


def test_traces_by_episode_fields_and_cache(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config())
    lease = queue.claim(engine, "w", lease_s=30.0, run_id=run_id)
    assert lease is not None
    arrays = {"t": np.arange(4.0), "a": np.array([0, 1, 0, 1]), "e": np.ones(4)}
    batch = queue.MetricBatch(traces=[(0, arrays), (3, arrays)])
    queue.write_batch(engine, lease, batch, lease_s=30.0)
    cache = CountingCache()
    with read_session(engine) as session:
        run = queries.get_run(session, run_id)
        assert queries.list_trace_episodes(session, run_id) == [0, 3]
        episode, last = queries.load_trace(session, run, cache=cache)
        assert episode == 3 and list(last) == ["t", "a", "e"]
        _, some = queries.load_trace(session, run, 0, fields=["e", "t"], cache=cache)
        assert list(some) == ["t", "e"]  # the stored order
        queries.load_trace(session, run, 0, cache=cache)
        assert cache.loads == 2  # one decode per (run, attempt, episode)
        with pytest.raises(TraceFieldsNotFound) as missing:
            queries.load_trace(session, run, 0, fields=["t", "altitude"])
        assert missing.value.missing == ["altitude"] and missing.value.available == ["t", "a", "e"]
        with pytest.raises(TraceNotFound, match="episode 1"):
            queries.load_trace(session, run, 1)


def test_sweep_reads(engine: Engine) -> None:
    first, first_ids = queue.enqueue_sweep(engine, "a", {"k": 1}, [config(0), config(1)])
    second, _ = queue.enqueue_sweep(engine, "b", {}, [config(2)])
    with read_session(engine) as session:
        sweeps, total = queries.list_sweeps(session, limit=1)
        assert [sweep.id for sweep in sweeps] == [second] and total == 2
        assert queries.sweep_run_ids(session, first) == first_ids
        assert queries.get_sweep(session, first).grid == {"k": 1}
        assert queries.find_sweep(session, "b").id == second  # type: ignore[union-attr]
        assert queries.find_sweep(session, "c") is None


def _cells(seeds: int) -> list[PlannedCell]:
    return [PlannedCell(f"run {seed}", config(seed), ("t",)) for seed in range(seeds)]


def test_the_sweep_planner_dry_run_classifies_like_the_apply(engine: Engine) -> None:
    preview = ensure_sweep(engine, "grid", {"seeds": 3}, _cells(3), dry_run=True)
    assert (preview.sweep_id, preview.new) == (None, ["run 0", "run 1", "run 2"])
    assert preview.planned == 3 and not hasattr(preview, "created")
    with read_session(engine) as session:
        assert queries.list_sweeps(session) == ([], 0)  # nothing written

    plan = ensure_sweep(engine, "grid", {"seeds": 3}, _cells(3))
    assert (
        plan.sweep_id is not None
        and len(plan.created) == 3
        and plan.new == ["run 0", "run 1", "run 2"]
    )
    with write_session(engine) as session:
        session.execute(
            update(Run).where(Run.id == plan.created[0]).values(status=RunStatus.FAILED.value)
        )
    again = ensure_sweep(engine, "grid", {"seeds": 4}, _cells(4), dry_run=True)
    assert again.sweep_id == plan.sweep_id and again.new == ["run 3"]
    assert again.requeued == [plan.created[0]] and again.kept == plan.created[1:]
    assert sweep_status(engine, plan.sweep_id)["failed"] == 1  # the dry run requeued nothing

    grown = ensure_sweep(engine, "grid", {"seeds": 4}, _cells(4))
    assert (grown.new, grown.requeued, len(grown.created)) == (["run 3"], again.requeued, 1)
    counts = sweep_status(engine, plan.sweep_id)
    assert counts["queued"] == 4 and counts["failed"] == 0
    with read_session(engine) as session:
        assert queries.get_sweep(session, plan.sweep_id).grid == {"seeds": 4}
        run = queries.get_run(session, grown.created[0])
        assert run.max_attempts == queue.DEFAULT_MAX_ATTEMPTS and run.tags == ["t"]
    with pytest.raises(ValueError, match="unique"):
        ensure_sweep(engine, "grid", {}, [*_cells(1), *_cells(1)])

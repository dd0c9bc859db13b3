"""Queue operations and storage, in-process, on SQLite and PostgreSQL."""

from __future__ import annotations

import math
import threading
from datetime import timedelta

import numpy as np
import pytest
from sqlalchemy import Engine, func, inspect, select, text

from db import queries, queue
from db.engine import (
    database_url_for_display,
    make_engine,
    normalize_url,
    read_session,
    upgrade_to_head,
)
from db.models import EpisodeMetric, Run, RunStatus, Trace, utc_now
from db.traces import decode_trace, encode_trace
from worker.config import RunConfig

pytestmark = pytest.mark.timeout(60)
LEASE_S = 30.0


def config(seed: int = 0, algorithm: str = "always", rho_c: float = 0.01) -> dict:
    return RunConfig(algorithm=algorithm, seed=seed, rho_c=rho_c).model_dump(mode="json")


def episode(index: int, value: float = -1.0) -> dict:
    return {
        "episode": index,
        "env_step": 5 * (index + 1),
        "train_return": value,
        "A_f": 0.8,
        "E_mpc": 0.05,
        "length": 5,
    }


def evaluation(index: int) -> dict:
    return {
        "episode": index,
        "env_step": 5 * (index + 1),
        "eval_return": -2.0,
        "cost": 2.0,
        "A_f": 0.7,
        "E_mpc": 0.06,
        "mpc_solves": 4,
        "mpc_time_s": 0.01,
    }


def current_rows(engine: Engine, run_id: int) -> list[int]:
    with read_session(engine) as session:
        return [m.episode for m in queries.list_episodes(session, run_id)]


def test_schema_upgrade_is_idempotent_and_matches_models(engine: Engine) -> None:
    upgrade_to_head(engine)  # second time: nothing to do
    tables = set(inspect(engine).get_table_names())
    assert {"runs", "sweeps", "episode_metrics", "traces", "artifacts", "alembic_version"} <= tables
    from alembic.autogenerate import compare_metadata
    from alembic.migration import MigrationContext

    from db.models import Base

    with engine.connect() as connection:
        differences = compare_metadata(MigrationContext.configure(connection), Base.metadata)
        if engine.dialect.name == "sqlite":
            # Migration 0003 adds runs.source_run_id's foreign key as a column constraint (ADD
            # COLUMN ... REFERENCES), whose ON DELETE SQLAlchemy's SQLite reflection does not
            # parse; SQLite's own catalogue shows it.
            differences = [d for d in differences if not _is_source_run_fk(d)]
            keys = connection.exec_driver_sql("PRAGMA foreign_key_list(runs)").all()
            assert ("runs", "source_run_id", "id", "SET NULL") in [
                (k[2], k[3], k[4], k[6]) for k in keys
            ]
    assert differences == [], f"models and migrations differ: {differences}"


def _is_source_run_fk(difference: tuple) -> bool:
    kind, constraint = difference[0], difference[1]
    return (
        kind in ("add_fk", "remove_fk")
        and constraint.table.name == "runs"
        and [c.name for c in constraint.columns] == ["source_run_id"]
    )


def test_sqlite_connection_settings(tmp_path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'sub' / 'x.sqlite3'}")
    with engine.connect() as connection:
        assert connection.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert connection.exec_driver_sql("PRAGMA synchronous").scalar() == 1  # NORMAL
        assert connection.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
        assert (connection.exec_driver_sql("PRAGMA busy_timeout").scalar() or 0) >= 1000
    engine.dispose()


def test_url_normalisation() -> None:
    assert normalize_url("postgresql://u@h/db").drivername == "postgresql+psycopg"
    assert normalize_url("postgres://u@h/db").drivername == "postgresql+psycopg"
    with pytest.raises(ValueError, match="EMPC_DATABASE_URL"):
        normalize_url("mysql://u@h/db")
    shown = database_url_for_display("postgresql://user:secret@db.internal/empc")
    assert "secret" not in shown and "user" in shown


def test_enqueue_stores_config_and_filter_columns(engine: Engine) -> None:
    run_id = queue.enqueue(
        engine, config(seed=7, algorithm="periodic", rho_c=0.5), name="p", tags=["a", "a", "b"]
    )
    with read_session(engine) as session:
        run = session.get(Run, run_id)
        assert run is not None
        assert (run.status, run.algorithm, run.rho_c, run.seed, run.attempt) == (
            "queued",
            "periodic",
            0.5,
            7,
            0,
        )
        assert run.tags == ["a", "b"]
        assert RunConfig.model_validate(run.config).hyperparameters == {"period_steps": 2}
        assert run.summary is None


@pytest.mark.parametrize(
    ("bad", "field"),
    [
        ({"rho_c": 0.1, "seed": 0}, "config.algorithm"),
        ({"algorithm": "always", "rho_c": math.nan, "seed": 0}, "config"),
        ({"algorithm": "always", "rho_c": 0.1, "seed": "x"}, "config.seed"),
    ],
)
def test_enqueue_rejects_bad_config_naming_the_field(engine: Engine, bad: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        queue.enqueue(engine, bad)
    with read_session(engine) as session:
        assert session.scalar(select(func.count()).select_from(Run)) == 0


def test_tag_filter_applies_before_the_page_limit(engine: Engine) -> None:
    tagged = [queue.enqueue(engine, config(seed=s), tags=["grid", "x"]) for s in range(3)]
    for s in range(3, 8):  # newer, untagged runs that would fill a page filtered afterwards
        queue.enqueue(engine, config(seed=s), tags=["gridx"])
    with read_session(engine) as session:
        page, total = queries.list_runs(session, queries.RunFilters(tag="grid"), limit=2)
        assert [run.id for run in page] == tagged[:0:-1]  # newest first, two of three
        assert total == 3
        unmatched = queries.list_runs(session, queries.RunFilters(tag="gri"))
        assert unmatched == ([], 0), "a tag matches whole, not a prefix"


def test_sweep_enqueues_all_runs_in_one_transaction(engine: Engine) -> None:
    configs = [config(seed=s) for s in range(3)]
    sweep_id, run_ids = queue.enqueue_sweep(
        engine, "grid", {"seed": [0, 1, 2]}, configs, tags=["t"]
    )
    with read_session(engine) as session:
        runs, _ = queries.list_runs(session, queries.RunFilters(sweep_id=sweep_id), sort="id")
        assert [r.id for r in runs] == run_ids
        assert [r.seed for r in runs] == [0, 1, 2]
    with pytest.raises(ValueError, match=r"config\.algorithm"):
        queue.enqueue_sweep(engine, "bad", {}, [config(), {"seed": 1}])
    with read_session(engine) as session:
        assert (
            session.scalar(select(func.count()).select_from(Run)) == 3
        )  # nothing of the bad sweep


def test_claim_takes_oldest_and_increments_attempt(engine: Engine) -> None:
    first = queue.enqueue(engine, config(0))
    second = queue.enqueue(engine, config(1))
    lease = queue.claim(engine, "w", lease_s=LEASE_S, environment={"git_commit": "abc"})
    assert lease is not None and (lease.run_id, lease.attempt) == (first, 1)
    assert lease.config["seed"] == 0
    lease2 = queue.claim(engine, "w", lease_s=LEASE_S)
    assert lease2 is not None and lease2.run_id == second
    assert queue.claim(engine, "w", lease_s=LEASE_S) is None
    run = queries_get(engine, first)
    assert (
        run.status == "running"
        and run.worker_id == "w"
        and run.environment == {"git_commit": "abc"}
    )


def queries_get(engine: Engine, run_id: int) -> Run:
    with read_session(engine) as session:
        return queries.get_run(session, run_id)


def run_log(engine: Engine, run_id: int) -> str:
    with read_session(engine) as session:
        return session.execute(select(Run.log).where(Run.id == run_id)).scalar_one() or ""


def test_concurrent_claims_never_share_a_run(engine: Engine) -> None:
    run_ids = {queue.enqueue(engine, config(i)) for i in range(40)}
    claimed: list[int] = []
    lock = threading.Lock()

    def claimer(name: str) -> None:
        while (lease := queue.claim(engine, name, lease_s=LEASE_S)) is not None:
            with lock:
                claimed.append(lease.run_id)

    threads = [threading.Thread(target=claimer, args=(f"t{i}",)) for i in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(30)
    assert sorted(claimed) == sorted(run_ids)


def test_batches_metrics_traces_and_completion(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config())
    lease = queue.claim(engine, "w", lease_s=LEASE_S)
    assert lease is not None
    trace: dict[str, np.ndarray] = {
        "t": np.linspace(0.2, 1.0, 5),
        "a": np.array([1, 0, 1, 1, 0], dtype=np.int8),
    }
    queue.write_batch(
        engine,
        lease,
        queue.MetricBatch(
            episodes=[episode(0), episode(1)],
            evaluations=[evaluation(1)],
            traces=[(1, trace)],
            progress=0.5,
            log_lines=["hello"],
        ),
        lease_s=LEASE_S,
    )
    queue.complete(
        engine,
        lease,
        {
            "return": -2.0,
            "cost": 2.0,
            "A_f": 0.7,
            "E_mpc": 0.06,
            "mpc_solves": 4.0,
            "mpc_time_s": 0.01,
            "wall_time_s": 0.5,
            "cost_std": 0.1,
            "A_f_std": 0.0,
            "E_mpc_std": 0.01,
        },
        batch=queue.MetricBatch(episodes=[episode(2)]),
        artifacts=[
            {"kind": "final", "path": "artifacts/x.zip", "size_bytes": 3, "sha256": "0" * 64}
        ],
    )
    with read_session(engine) as session:
        run = session.get(Run, run_id)
        assert run is not None
        assert run.status == "succeeded" and run.progress == 1.0 and run.finished_at is not None
        assert run.summary == {
            "return": -2.0,
            "cost": 2.0,
            "A_f": 0.7,
            "E_mpc": 0.06,
            "mpc_solves": 4.0,
            "mpc_time_s": 0.01,
            "wall_time_s": 0.5,
            "cost_std": 0.1,
            "A_f_std": 0.0,
            "E_mpc_std": 0.01,
            # keys the summary did not give (stored before they existed, or optional) stay None
            "outcome_ok": None,
            "outcome_off_path": None,
            "outcome_left_band": None,
            "validation_cost": None,
            "best_cost": None,
            "best_A_f": None,
            "best_E_mpc": None,
            "guard_solves": None,
        }
        assert run.evaluation is None
        assert "hello" in run.log
        assert [a.kind for a in run.artifacts] == ["final"]
        rows = queries.list_episodes(session, run_id)
        assert [r.episode for r in rows] == [0, 1, 2]
        assert (
            rows[0].eval_return is None
            and rows[1].eval_cost == 2.0
            and rows[1].eval_mpc_solves == 4
        )
        assert [r.episode for r in queries.list_episodes(session, run_id, after_episode=0)] == [
            1,
            2,
        ]
        assert queries.list_trace_episodes(session, run_id) == [1]
        stored = queries.get_trace(session, run_id, 1)
        assert stored is not None and list(stored) == ["t", "a"]
        np.testing.assert_array_equal(stored["a"], trace["a"])
        assert stored["a"].dtype == np.int8
        sorted_runs, _ = queries.list_runs(session, sort="return")
        assert sorted_runs[0].id == run_id


def test_evaluation_without_episode_row_gets_its_own_row(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config())
    lease = queue.claim(engine, "w", lease_s=LEASE_S)
    assert lease is not None
    queue.write_batch(
        engine, lease, queue.MetricBatch(evaluations=[evaluation(4)]), lease_s=LEASE_S
    )
    with read_session(engine) as session:
        (row,) = queries.list_episodes(session, run_id)
        assert (row.episode, row.env_step, row.train_return, row.eval_return) == (4, 25, None, -2.0)


@pytest.mark.parametrize("poison", ["episode", "evaluation", "trace", "progress", "summary"])
def test_non_finite_values_are_never_stored(engine: Engine, poison: str) -> None:
    run_id = queue.enqueue(engine, config())
    lease = queue.claim(engine, "w", lease_s=LEASE_S)
    assert lease is not None
    good = episode(0)
    batch = queue.MetricBatch(episodes=[good])
    if poison == "episode":
        batch.episodes.append(episode(1, math.nan))
    elif poison == "evaluation":
        batch.evaluations.append({**evaluation(0), "E_mpc": math.inf})
    elif poison == "trace":
        batch.traces.append((0, {"t": np.array([0.2, math.nan])}))
    elif poison == "progress":
        batch.progress = math.nan
    with pytest.raises(queue.NonFiniteMetric):
        if poison == "summary":
            queue.complete(engine, lease, {"return": math.nan}, batch=batch)
        else:
            queue.write_batch(engine, lease, batch, lease_s=LEASE_S)
    assert current_rows(engine, run_id) == []  # all or nothing: the good row is not there either
    assert queries_get(engine, run_id).status == "running"


def test_fencing_rejects_a_stale_attempt(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config())
    stale = queue.claim(engine, "old", lease_s=0.01)
    assert stale is not None
    queue.write_batch(engine, stale, queue.MetricBatch(episodes=[episode(0)]), lease_s=0.01)
    changed = queue.requeue_stalled(engine, now=utc_now() + timedelta(seconds=1))
    assert [(c.run_id, c.new_status) for c in changed] == [(run_id, RunStatus.QUEUED)]
    # Requeued but not yet claimed: the stale worker is already fenced out.
    with pytest.raises(queue.LeaseLost):
        queue.heartbeat(engine, stale, lease_s=LEASE_S)
    fresh = queue.claim(engine, "new", lease_s=LEASE_S)
    assert fresh is not None and fresh.attempt == 2
    for write in (
        lambda: queue.write_batch(
            engine, stale, queue.MetricBatch(episodes=[episode(1)]), lease_s=LEASE_S
        ),
        lambda: queue.complete(engine, stale, {"return": 1.0}),
        lambda: queue.fail(engine, stale, "stale"),
        lambda: queue.release(engine, stale, "stale"),
    ):
        with pytest.raises(queue.LeaseLost):
            write()
    queue.write_batch(
        engine, fresh, queue.MetricBatch(episodes=[episode(0), episode(1)]), lease_s=LEASE_S
    )
    queue.complete(engine, fresh, {"return": -1.0})
    run = queries_get(engine, run_id)
    assert (run.status, run.attempt, run.worker_id, run.return_) == ("succeeded", 2, "new", -1.0)
    assert current_rows(engine, run_id) == [0, 1]  # the current attempt's rows only
    with read_session(engine) as session:
        attempts = session.execute(
            select(EpisodeMetric.attempt, EpisodeMetric.episode)
            .where(EpisodeMetric.run_id == run_id)
            .order_by(EpisodeMetric.attempt, EpisodeMetric.episode)
        ).all()
    assert [tuple(a) for a in attempts] == [(1, 0), (2, 0), (2, 1)]


def test_stalled_runs_fail_after_max_attempts(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config(), max_attempts=2)
    later = utc_now() + timedelta(seconds=5)
    for expected in (RunStatus.QUEUED, RunStatus.FAILED):
        assert queue.claim(engine, "w", lease_s=0.01) is not None
        (changed,) = queue.requeue_stalled(engine, now=later)
        assert changed.new_status == expected
    run = queries_get(engine, run_id)
    assert run.status == "failed" and "lease expired on attempt 2 of 2" in (run.error or "")
    assert queue.claim(engine, "w", lease_s=LEASE_S) is None


def test_live_leases_are_not_swept(engine: Engine) -> None:
    queue.enqueue(engine, config())
    assert queue.claim(engine, "w", lease_s=LEASE_S) is not None
    assert queue.requeue_stalled(engine) == []


def test_cancel_queued_running_and_finished(engine: Engine) -> None:
    queued = queue.enqueue(engine, config(0))
    running = queue.enqueue(engine, config(1))
    assert queue.cancel(engine, queued) == RunStatus.CANCELLED
    lease = queue.claim(engine, "w", lease_s=LEASE_S)
    assert lease is not None and lease.run_id == running  # the cancelled one is never claimed
    assert queue.cancel(engine, running) == RunStatus.RUNNING
    assert queue.heartbeat(engine, lease, lease_s=LEASE_S).cancel_requested
    queue.finish(engine, lease, RunStatus.CANCELLED, stopped_early=True)
    assert queue.cancel(engine, running) == RunStatus.CANCELLED
    with pytest.raises(queue.RunNotFound):
        queue.cancel(engine, 999_999)


def test_stalled_run_with_cancel_request_ends_cancelled(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config())
    assert queue.claim(engine, "w", lease_s=0.01) is not None
    queue.cancel(engine, run_id)
    (changed,) = queue.requeue_stalled(engine, now=utc_now() + timedelta(seconds=5))
    assert changed.new_status == RunStatus.CANCELLED
    assert queries_get(engine, run_id).status == "cancelled"


def test_release_requeues_without_using_an_attempt(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config(), max_attempts=1)
    lease = queue.claim(engine, "w", lease_s=LEASE_S)
    assert lease is not None
    assert queue.release(engine, lease, "shutdown") == RunStatus.QUEUED
    run = queries_get(engine, run_id)
    assert (run.status, run.max_attempts, run.worker_id) == ("queued", 2, None)
    again = queue.claim(engine, "w2", lease_s=LEASE_S)
    assert again is not None and again.attempt == 2


def test_hand_back_requeues_a_lost_attempt_at_once_and_counts_it(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config(), max_attempts=2)
    lease = queue.claim(engine, "ray:d", lease_s=LEASE_S)
    assert lease is not None
    assert queue.hand_back(engine, lease, "its Ray task was lost (NodeDiedError)") == (
        RunStatus.QUEUED
    )
    run = queries_get(engine, run_id)
    assert (run.status, run.max_attempts, run.worker_id, run.lease_expires_at) == (
        "queued",
        2,
        None,
        None,
    )
    assert "attempt 1: its Ray task was lost (NodeDiedError); requeued" in run_log(engine, run_id)
    with pytest.raises(queue.LeaseLost):  # once only: the attempt is no longer current
        queue.hand_back(engine, lease, "again")
    second = queue.claim(engine, "ray:d", lease_s=LEASE_S)
    assert second is not None and second.attempt == 2
    assert queue.hand_back(engine, second, "lost again") == RunStatus.FAILED
    run = queries_get(engine, run_id)
    assert run.status == "failed" and "attempt 2 of 2 lost: lost again" in (run.error or "")
    assert run.finished_at is not None


def test_hand_back_after_a_cancel_request_ends_cancelled(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config())
    lease = queue.claim(engine, "ray:d", lease_s=LEASE_S)
    assert lease is not None
    queue.cancel(engine, run_id)
    assert queue.hand_back(engine, lease, "its Ray task was cancelled") == RunStatus.CANCELLED
    assert queries_get(engine, run_id).status == "cancelled"


def test_record_placement_keeps_every_attempts_node(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config(), max_attempts=3)
    nodes = [("n1", "10.0.0.1"), ("n2", "10.0.0.2")]
    for attempt, (node_id, address) in enumerate(nodes, start=1):
        lease = queue.claim(engine, "ray:d", lease_s=LEASE_S)  # no environment: kept as it is
        assert lease is not None and lease.attempt == attempt
        placement = {"executor": "ray", "node_id": node_id, "node_address": address}
        queue.record_placement(engine, lease, {"hostname": f"host-{attempt}"}, placement)
        if attempt == 1:
            queue.hand_back(engine, lease, "lost")
    environment = queries_get(engine, run_id).environment or {}
    assert environment["hostname"] == "host-2"  # the machine of the current attempt
    assert environment["placement"] == {"attempt": 2, **placement}
    assert [(p["attempt"], p["node_id"], p["node_address"]) for p in environment["placements"]] == [
        (1, "n1", "10.0.0.1"),
        (2, "n2", "10.0.0.2"),
    ]
    # Fenced: a stale attempt records nothing.
    stale = queue.Lease(run_id, 1, "ray:d", {}, utc_now())
    with pytest.raises(queue.LeaseLost):
        queue.record_placement(engine, stale, {}, {"node_id": "n9"})
    assert len((queries_get(engine, run_id).environment or {})["placements"]) == 2


def test_retry_and_delete(engine: Engine, tmp_path) -> None:
    run_id = queue.enqueue(engine, config())
    lease = queue.claim(engine, "w", lease_s=LEASE_S)
    assert lease is not None
    with pytest.raises(queue.InvalidTransition, match="cancel it first"):
        queue.delete_run(engine, run_id)
    (tmp_path / "artifacts").mkdir()
    (tmp_path / "artifacts" / "m.zip").write_bytes(b"abc")
    queue.fail(
        engine,
        lease,
        "boom",
        batch=queue.MetricBatch(episodes=[episode(0)], traces=[(0, {"t": np.ones(2)})]),
    )
    with pytest.raises(queue.InvalidTransition):
        queue.retry(engine, queue.enqueue(engine, config(1)))
    queue.retry(engine, run_id)
    run = queries_get(engine, run_id)
    assert (run.status, run.error) == ("queued", None)
    assert current_rows(engine, run_id) == [0]  # still attempt 1 until claimed again
    lease = queue.claim(engine, "w", lease_s=LEASE_S)
    assert lease is not None and lease.run_id == run_id and lease.attempt == 2
    assert current_rows(engine, run_id) == []
    queue.complete(
        engine,
        lease,
        {"return": 0.0},
        artifacts=[
            {"kind": "final", "path": "artifacts/m.zip", "size_bytes": 3, "sha256": "0" * 64}
        ],
    )
    removed = queue.delete_run(engine, run_id, data_dir=tmp_path)
    assert removed == [(tmp_path / "artifacts" / "m.zip").resolve()]
    assert not (tmp_path / "artifacts" / "m.zip").exists()
    with read_session(engine) as session:
        assert session.get(Run, run_id) is None
        assert session.scalar(select(func.count()).select_from(EpisodeMetric)) == 0
        assert session.scalar(select(func.count()).select_from(Trace)) == 0
    with pytest.raises(queue.RunNotFound):
        queue.delete_run(engine, run_id)


def test_status_counts(engine: Engine) -> None:
    queue.enqueue(engine, config(0))
    queue.cancel(engine, queue.enqueue(engine, config(1)))
    sweep_id, _ = queue.enqueue_sweep(engine, "grid", {}, [config(2), config(3)])
    with read_session(engine) as session:
        counts = queries.status_counts(session)
        in_sweep = queries.status_counts(session, sweep_id=sweep_id)
    assert counts == {"queued": 3, "running": 0, "succeeded": 0, "failed": 0, "cancelled": 1}
    assert in_sweep == {"queued": 2, "running": 0, "succeeded": 0, "failed": 0, "cancelled": 0}


def test_trace_codec_round_trip_and_validation() -> None:
    arrays: dict[str, np.ndarray] = {
        "t": np.arange(3, dtype=np.float64),
        "solver_status": np.array([0, 1, 2], dtype=np.int8),
    }
    back = decode_trace(encode_trace(arrays))
    assert list(back) == ["t", "solver_status"]
    for name, array in arrays.items():
        np.testing.assert_array_equal(back[name], array)
        assert back[name].dtype == array.dtype
    bad_traces: list[tuple[dict[str, np.ndarray], str]] = [
        ({"t": np.ones((2, 2))}, "1-D"),
        ({"t": np.ones(2), "a": np.ones(3)}, "lengths"),
        ({"t": np.array(["x"])}, "numbers"),
        ({}, "no arrays"),
    ]
    for bad, message in bad_traces:
        with pytest.raises(ValueError, match=message):
            encode_trace(bad)


def test_migrations_race_between_processes(db_url: str) -> None:
    """Several processes upgrading the same empty database at once all succeed."""
    import subprocess
    import sys

    code = "import sys; from db.engine import upgrade_to_head; upgrade_to_head(sys.argv[1])"
    processes = [
        subprocess.Popen([sys.executable, "-c", code, db_url], stderr=subprocess.PIPE)
        for _ in range(3)
    ]
    errors = [p.communicate(timeout=50)[1].decode() for p in processes]
    assert [p.returncode for p in processes] == [0, 0, 0], errors
    engine = make_engine(db_url)
    with engine.connect() as connection:
        assert connection.execute(text("SELECT count(*) FROM alembic_version")).scalar() == 1
    engine.dispose()


def test_sweep_skips_leases_the_caller_holds(engine: Engine) -> None:
    run_id = queue.enqueue(engine, config())
    lease = queue.claim(engine, "w", lease_s=0.01)
    assert lease is not None
    later = utc_now() + timedelta(seconds=5)
    assert queue.requeue_stalled(engine, now=later, exclude=[(run_id, lease.attempt)]) == []
    assert [c.run_id for c in queue.requeue_stalled(engine, now=later, exclude=[(run_id, 99)])] == [
        run_id
    ]


def test_migrate_command_upgrades_an_empty_database(db_url: str) -> None:
    import subprocess
    import sys

    result = subprocess.run(
        [sys.executable, "-m", "worker.cli", "migrate", "--database-url", db_url],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    assert "schema at head" in result.stdout
    engine = make_engine(db_url)
    assert "runs" in inspect(engine).get_table_names()
    engine.dispose()


def test_a_later_evaluation_of_the_same_episode_replaces_the_earlier_trace(engine: Engine) -> None:
    # A periodic evaluation after the last complete episode, then the final evaluation with the
    # same episode index (the budget ended mid-episode): last wins, nothing fails.
    run_id = queue.enqueue(engine, config())
    lease = queue.claim(engine, "w", lease_s=LEASE_S)
    assert lease is not None
    periodic: dict[str, np.ndarray] = {"t": np.linspace(0.2, 1.0, 5), "a": np.zeros(5, np.int8)}
    final: dict[str, np.ndarray] = {"t": np.linspace(0.2, 1.0, 5), "a": np.ones(5, np.int8)}
    queue.write_batch(
        engine,
        lease,
        queue.MetricBatch(
            episodes=[episode(0)], evaluations=[evaluation(0)], traces=[(0, periodic)]
        ),
        lease_s=LEASE_S,
    )
    queue.write_batch(
        engine,
        lease,
        queue.MetricBatch(evaluations=[evaluation(0)], traces=[(0, final), (0, final)]),
        lease_s=LEASE_S,
    )
    with read_session(engine) as session:
        assert queries.list_trace_episodes(session, run_id) == [0]
        stored = queries.get_trace(session, run_id, 0)
        assert stored is not None
        np.testing.assert_array_equal(stored["a"], final["a"])
        assert [r.episode for r in queries.list_episodes(session, run_id)] == [0]

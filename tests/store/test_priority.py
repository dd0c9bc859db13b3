"""Priority scheduling: workers claim the queued run of highest priority first, the oldest among
equals; grid plans set priorities from expected durations; migration 0005 adds the column.

On SQLite and PostgreSQL (``db_url`` is parametrised over both).
"""

from __future__ import annotations

import pytest
from sqlalchemy import Engine, inspect, select, text, update

from db import queue
from db.engine import MIGRATIONS_DIR, make_engine, read_session, upgrade_to, write_session, writer
from db.models import Run, RunStatus
from db.sweeps import PlannedCell, cells_of, ensure_sweep
from tests.store import doubles
from tests.store.conftest import WorkerPool, wait_until
from worker.config import RunConfig
from worker.config.grids.table_one import table_one_runs

pytestmark = pytest.mark.timeout(120)
LEASE_S = 30.0
LONG, MEDIUM, SHORT = 510, 240, 5  # expected seconds: ppo_lstm, ppo, a baseline


def config(seed: int = 0, algorithm: str = "always") -> dict:
    return RunConfig(algorithm=algorithm, seed=seed).model_dump(mode="json")


def claim_all(engine: Engine, workers: tuple[str, ...] = ("w0", "w1")) -> list[tuple[str, int]]:
    """Two workers (two ``claim`` callers) taking turns until the queue is empty: (worker, run)."""
    claimed = []
    while True:
        took = False
        for worker in workers:
            lease = queue.claim(engine, worker, lease_s=LEASE_S)
            if lease is not None:
                claimed.append((worker, lease.run_id))
                took = True
        if not took:
            return claimed


def priorities(engine: Engine) -> dict[int, int]:
    with read_session(engine) as session:
        return {row.id: row.priority for row in session.execute(select(Run.id, Run.priority))}


# --- the claim order ---------------------------------------------------------------------


def test_two_workers_claim_the_longest_run_first_and_ties_in_creation_order(
    engine: Engine,
) -> None:
    # Created short, long, short, medium, long, short, medium: the order of creation is not
    # the order of length.
    kinds = [SHORT, LONG, SHORT, MEDIUM, LONG, SHORT, MEDIUM]
    ids = [queue.enqueue(engine, config(seed), priority=p) for seed, p in enumerate(kinds)]
    claimed = claim_all(engine)
    by_length = sorted(ids, key=lambda run_id: (-kinds[ids.index(run_id)], run_id))
    assert [run_id for _, run_id in claimed] == by_length
    # Round one: each worker takes one of the two long runs, the older first.
    assert claimed[:2] == [("w0", ids[1]), ("w1", ids[4])]
    assert [run_id for _, run_id in claimed[-3:]] == [ids[0], ids[2], ids[5]]  # ties: by id


def test_a_long_run_queued_later_is_claimed_before_older_short_ones(engine: Engine) -> None:
    first_short = queue.enqueue(engine, config(0), priority=SHORT)
    lease = queue.claim(engine, "w0", lease_s=LEASE_S)
    assert lease is not None and lease.run_id == first_short
    second_short = queue.enqueue(engine, config(1), priority=SHORT)
    long_run = queue.enqueue(engine, config(2), priority=LONG)
    assert [run_id for _, run_id in claim_all(engine)] == [long_run, second_short]


def test_only_claimable_runs_count_and_a_requeued_run_keeps_its_priority(engine: Engine) -> None:
    cancelled_long = queue.enqueue(engine, config(0), priority=LONG + 1)
    queue.cancel(engine, cancelled_long)
    long_run = queue.enqueue(engine, config(1), priority=LONG)
    short_run = queue.enqueue(engine, config(2), priority=SHORT)
    lease = queue.claim(engine, "w0", lease_s=LEASE_S)
    assert lease is not None and lease.run_id == long_run  # the cancelled one is not claimable
    # Given back (worker shutdown): it is the longest claimable run again.
    queue.release(engine, lease, "shutdown")
    again = queue.claim(engine, "w1", lease_s=LEASE_S)
    assert again is not None and (again.run_id, again.attempt) == (long_run, 2)
    # Retried, the cancelled run keeps its priority and goes first.
    queue.retry(engine, cancelled_long)
    assert [run_id for _, run_id in claim_all(engine)] == [cancelled_long, short_run]


def test_claim_by_id_ignores_priorities(engine: Engine) -> None:
    short_run = queue.enqueue(engine, config(0), priority=SHORT)
    queue.enqueue(engine, config(1), priority=LONG)
    lease = queue.claim(engine, "w0", lease_s=LEASE_S, run_id=short_run)
    assert lease is not None and lease.run_id == short_run


def test_negative_priorities_wait_behind_the_default(engine: Engine) -> None:
    low = queue.enqueue(engine, config(0), priority=-3)
    default = queue.enqueue(engine, config(1))
    assert priorities(engine) == {low: -3, default: 0}
    assert [run_id for _, run_id in claim_all(engine)] == [default, low]


@pytest.mark.parametrize("bad", [True, 1.5, "3", 1_000_001, -1_000_001])
def test_bad_priority_is_refused_naming_the_field(engine: Engine, bad: object) -> None:
    with pytest.raises(ValueError, match="priority"):
        queue.enqueue(engine, config(), priority=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="priorities"):
        queue.enqueue_sweep(engine, "s", {}, [config(0), config(1)], priorities=[1])
    with read_session(engine) as session:
        assert session.execute(select(Run.id)).first() is None


def test_the_claim_query_reads_the_priority_index(engine: Engine) -> None:
    query = "SELECT id FROM runs WHERE status = 'queued' ORDER BY priority DESC, id LIMIT 1"
    with engine.connect() as connection:
        if engine.dialect.name == "sqlite":
            plan = " ".join(
                str(row[-1]) for row in connection.exec_driver_sql(f"EXPLAIN QUERY PLAN {query}")
            )
            assert "ix_runs_status_priority_id" in plan and "TEMP B-TREE" not in plan, plan
        else:
            connection.exec_driver_sql("SET enable_seqscan = off")
            plan = " ".join(row[0] for row in connection.exec_driver_sql(f"EXPLAIN {query}"))
            assert "ix_runs_status_priority_id" in plan and "Sort" not in plan, plan


def scripted(engine: Engine, identity: int, priority: int, episode_s: float) -> int:
    """A run of the test double that sleeps ``episode_s`` (one episode)."""
    run = RunConfig(
        algorithm="always",
        seed=doubles.seed_for(doubles.OK, identity),
        eval_episodes=1,
        scenario={"episode_duration_s": episode_s * 100},
    )
    return queue.enqueue(engine, run.model_dump(mode="json"), priority=priority)


@pytest.mark.slow
def test_two_worker_processes_run_the_long_runs_first(engine: Engine, workers: WorkerPool) -> None:
    workers.extra_env["EMPC_WORKER_LEASE_S"] = "30"  # a busy machine must not look dead
    kinds = [SHORT, LONG, SHORT, SHORT, LONG, SHORT]
    ids = [scripted(engine, i, kind, 1.0 if kind == LONG else 0.01) for i, kind in enumerate(kinds)]
    processes = [workers.start(concurrency=1, exit_when_idle=True) for _ in range(2)]

    def finished() -> bool:
        with read_session(engine) as session:
            rows = session.execute(select(Run.status).where(Run.id.in_(ids))).scalars().all()
        return set(rows) == {RunStatus.SUCCEEDED.value}

    wait_until(finished, 90, "the runs to finish")
    for process in processes:
        assert process.wait(30) == 0, workers.log_text(process)
    with read_session(engine) as session:
        rows = session.execute(select(Run.id, Run.started_at).where(Run.id.in_(ids))).all()
    started = {row.id: row.started_at for row in rows if row.started_at is not None}
    assert sorted(started) == sorted(ids)
    long_ids = [run_id for run_id, kind in zip(ids, kinds, strict=True) if kind == LONG]
    short_ids = [run_id for run_id in ids if run_id not in long_ids]
    # Every long run was claimed before any short one, though created after some of them.
    assert max(started[i] for i in long_ids) < min(started[i] for i in short_ids), started


# --- grids: priorities from expected durations ---------------------------------------------


def test_a_planned_table_one_grid_is_claimed_longest_first(engine: Engine) -> None:
    planned = table_one_runs("paper", seeds=1)
    plan = ensure_sweep(engine, "Table I", {}, cells_of(planned))
    assert len(plan.created) == len(planned)
    with read_session(engine) as session:
        stored = {
            row.id: (row.algorithm, row.priority)
            for row in session.execute(select(Run.id, Run.algorithm, Run.priority))
        }
    claimed = [run_id for _, run_id in claim_all(engine)]
    assert claimed == sorted(stored, key=lambda run_id: (-stored[run_id][1], run_id))
    # The three ppo_lstm runs (one per rho_c) first, then by expected length; the baselines,
    # planned (and created) first, last, in the order they were planned.
    algorithms = [stored[run_id][0] for run_id in claimed]
    assert algorithms[:3] == ["ppo_lstm"] * 3
    learners = [
        a for a in dict.fromkeys(algorithms) if a not in ("always", "periodic", "threshold")
    ]
    assert learners == ["ppo_lstm", "ddqn_lstm_per", "sac", "ppo", "ddqn", "lstdq"]
    baselines = [run_id for run_id in claimed if stored[run_id][1] == stored[claimed[-1]][1]]
    assert baselines == sorted(baselines) and len(baselines) == len(planned) - 6 * 3


def test_replanning_gives_queued_and_requeued_runs_the_plans_priority(engine: Engine) -> None:
    cells = [PlannedCell(f"cell {seed}", config(seed)) for seed in range(4)]  # all priority 0
    first = ensure_sweep(engine, "grid", {}, cells)
    ids = sorted(first.created)
    lease = queue.claim(engine, "w0", lease_s=LEASE_S)
    assert lease is not None and lease.run_id == ids[0]  # running: keeps its priority
    with write_session(engine) as session:
        session.execute(update(Run).where(Run.id == ids[1]).values(status="failed"))
    planned = [PlannedCell(c.name, c.config, priority=10 * (i + 1)) for i, c in enumerate(cells)]
    again = ensure_sweep(engine, "grid", {}, planned)
    assert again.created == [] and again.requeued == [ids[1]]
    assert again.reprioritised == ids[1:]
    assert priorities(engine) == {ids[0]: 0, ids[1]: 20, ids[2]: 30, ids[3]: 40}
    assert ensure_sweep(engine, "grid", {}, planned).reprioritised == []  # nothing left to change
    assert [run_id for _, run_id in claim_all(engine)] == [ids[3], ids[2], ids[1]]


def test_a_sweep_queues_each_run_with_its_priority(engine: Engine) -> None:
    _, ids = queue.enqueue_sweep(
        engine, "s", {}, [config(0), config(1), config(2)], priorities=[1, 3, 2]
    )
    assert priorities(engine) == dict(zip(ids, [1, 3, 2], strict=True))
    _, default = queue.enqueue_sweep(engine, "t", {}, [config(3)])
    assert priorities(engine)[default[0]] == 0


# --- migration 0005 --------------------------------------------------------------------------


def _insert_as_revision_0004(engine: Engine, run_id: int, status: str = "queued") -> None:
    """A run row as code of revision 0004 writes it (no priority column named)."""
    with engine.begin() as connection:
        connection.execute(
            text(
                "INSERT INTO runs (id, name, algorithm, config, rho_c, seed, tags, status, "
                "cancel_requested, progress, attempt, max_attempts, created_at, log, "
                "stopped_early) VALUES (:id, 'old', 'always', :config, 0.01, 0, '[]', :status, "
                "false, 0.0, 0, 3, '2026-01-01 00:00:00', '', false)"
            ),
            {
                "id": run_id,
                "config": '{"algorithm": "always", "rho_c": 0.01, "seed": 0}',
                "status": status,
            },
        )


def _downgrade_to(engine: Engine, revision: str) -> None:
    from alembic import command
    from alembic.config import Config

    alembic_config = Config()
    alembic_config.set_main_option("script_location", str(MIGRATIONS_DIR))
    with writer(engine).connect() as connection, connection.begin():
        alembic_config.attributes["connection"] = connection
        command.downgrade(alembic_config, revision)


def test_migrating_a_0004_database_keeps_its_runs_and_old_code_keeps_inserting(
    db_url: str,
) -> None:
    engine = make_engine(db_url)
    try:
        upgrade_to(engine, "0004")
        assert "priority" not in {c["name"] for c in inspect(engine).get_columns("runs")}
        _insert_as_revision_0004(engine, 7, "succeeded")
        _insert_as_revision_0004(engine, 8)
        with engine.begin() as connection:
            connection.execute(
                text(
                    "INSERT INTO episode_metrics (run_id, attempt, episode, env_step) "
                    "VALUES (7, 1, 0, 100)"
                )
            )
        upgrade_to(engine, "head")
        columns = {c["name"]: c for c in inspect(engine).get_columns("runs")}
        assert columns["priority"]["nullable"] is False
        indexes = {i["name"] for i in inspect(engine).get_indexes("runs")}
        assert "ix_runs_status_priority_id" in indexes
        with read_session(engine) as session:
            old = session.get(Run, 7)
            assert old is not None and (old.name, old.status, old.priority) == (
                "old",
                "succeeded",
                0,
            )
        # A worker of revision 0004 still inserts without the column (the server default).
        _insert_as_revision_0004(engine, 9)
        long_run = queue.enqueue(engine, config(1), priority=LONG)
        assert priorities(engine) == {7: 0, 8: 0, 9: 0, long_run: LONG}
        assert [run_id for _, run_id in claim_all(engine)] == [long_run, 8, 9]
        # Down and up again: the rows and their metrics stay (no table copy on SQLite).
        _downgrade_to(engine, "0004")
        assert "priority" not in {c["name"] for c in inspect(engine).get_columns("runs")}
        upgrade_to(engine, "head")
        with read_session(engine) as session:
            assert sorted(session.execute(select(Run.id)).scalars()) == sorted([7, 8, 9, long_run])
            assert {p for p in session.execute(select(Run.priority)).scalars()} == {0}
            rows = session.execute(text("SELECT count(*) FROM episode_metrics")).scalar_one()
            assert rows == 1
            assert session.get(Run, 8).status == RunStatus.RUNNING.value  # type: ignore[union-attr]
    finally:
        engine.dispose()

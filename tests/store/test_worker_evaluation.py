"""The final evaluation through real ``empc worker`` processes: the result's evaluation JSON and
episodes reach the store, the NaN guard covers them, a re-evaluation's checkpoints are resolved
against the data directory (or the run fails without starting), and ``--run-id`` restricts a
worker to given runs. The runs execute ``tests.store.doubles:scripted``."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import Engine

from db import queries, queue
from db.engine import read_session
from tests.store import doubles
from tests.store.conftest import WorkerPool, executions, run_row
from worker.config import RunConfig, reevaluation_config

pytestmark = pytest.mark.timeout(120)
WORKER_EXIT_S = 60


def learned_config(behaviour: int = doubles.OK) -> dict:
    return RunConfig(
        algorithm="ddqn",
        seed=doubles.seed_for(behaviour),
        eval_episodes=2,
        scenario={"episode_duration_s": 0.1},
    ).model_dump(mode="json")


def checkpoint(pool: WorkerPool, kind: str, size: int) -> str:
    """A checkpoint file of run 1 in the pool's data directory; its path relative to it."""
    relative = Path("artifacts") / "run-1" / "attempt-1" / f"{kind}.zip"
    (pool.data_dir / relative).parent.mkdir(parents=True, exist_ok=True)
    (pool.data_dir / relative).write_bytes(b"x" * size)
    return str(relative)


def run_worker_until_idle(pool: WorkerPool, run_ids: list[int]) -> str:
    args = [part for run_id in run_ids for part in ("--run-id", str(run_id))]
    process = pool.start(exit_when_idle=True, args=args)
    assert process.wait(WORKER_EXIT_S) == 0, pool.log_text(process)
    return pool.log_text(process)


def test_a_reevaluation_gets_absolute_checkpoints_and_stores_its_evaluation(
    engine: Engine, workers: WorkerPool
) -> None:
    source_config = learned_config()
    source = queue.enqueue(engine, source_config, name="trained")  # stays queued: not claimed
    checkpoints = {"final": checkpoint(workers, "final", 5), "best": checkpoint(workers, "best", 7)}
    config = reevaluation_config(
        source_config,
        {"evaluation.action_selection": "greedy"},
        source_run_id=source,
        checkpoints=checkpoints,
    )
    run_id = queue.enqueue(
        engine, config.model_dump(mode="json"), name="evaluation", source_run_id=source
    )
    run_worker_until_idle(workers, [run_id])

    run = run_row(engine, run_id)
    assert run.status == "succeeded", run.error
    data_dir = workers.data_dir.resolve()
    assert f"checkpoint final: {data_dir / checkpoints['final']} (5 bytes)" in run.log
    assert f"checkpoint best: {data_dir / checkpoints['best']} (7 bytes)" in run.log
    assert run.config["reevaluation"]["checkpoints"] == checkpoints  # stored relative
    assert run.source_run_id == source
    assert run.evaluation is not None and run.evaluation["action_selection"] == "greedy"
    with read_session(engine) as session:
        rows = queries.list_evaluation_episodes(session, run_id)
    assert [(r.model, r.set_name, r.start_index, r.cost) for r in rows] == [
        ("final", "x0", 0, 1.0),
        ("final", "x0", 1, 2.0),
    ]
    assert run_row(engine, source).status == "queued"  # --run-id: the older run was left alone
    assert [e[0] for e in executions(workers)] == [run_id]


@pytest.mark.parametrize(
    ("stored", "message"),
    [
        ("artifacts/run-1/attempt-1/gone.zip", "is missing from the data directory"),
        ("../outside.zip", "lies outside the data directory"),
    ],
)
def test_a_missing_checkpoint_fails_the_run_without_starting_it(
    engine: Engine, workers: WorkerPool, stored: str, message: str
) -> None:
    source_config = learned_config()
    source = queue.enqueue(engine, source_config)
    (workers.data_dir.parent / "outside.zip").write_bytes(b"not ours")
    config = reevaluation_config(
        source_config, {}, source_run_id=source, checkpoints={"final": stored}
    )
    run_id = queue.enqueue(engine, config.model_dump(mode="json"), source_run_id=source)
    run_worker_until_idle(workers, [run_id])
    run = run_row(engine, run_id)
    assert run.status == "failed"
    assert run.error is not None
    assert f"re-evaluation of run {source}: checkpoint 'final' ({stored})" in run.error
    assert message in run.error
    assert executions(workers) == []  # its process never started


def test_a_nan_in_the_evaluated_episodes_fails_the_run(engine: Engine, workers: WorkerPool) -> None:
    run_id = queue.enqueue(engine, learned_config(doubles.NAN_EVALUATION))
    run_worker_until_idle(workers, [run_id])
    run = run_row(engine, run_id)
    assert run.status == "failed"
    assert run.error is not None and "NaN guard: evaluated episode final/x0/0: cost is nan" in (
        run.error
    )
    assert run.evaluation is None and run.summary is None
    with read_session(engine) as session:
        assert queries.list_evaluation_episodes(session, run_id) == []

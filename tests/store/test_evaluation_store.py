"""The final evaluation in the store: summary keys, evaluation JSON, evaluated episodes, the NaN
guard on them, re-evaluation runs (source_run_id, claim by id) and migration 0003 of a 0002 file.
In-process, on SQLite and PostgreSQL."""

from __future__ import annotations

import math
from typing import Any

import pytest
from sqlalchemy import Engine, func, inspect, select, text

from db import queries, queue
from db.engine import make_engine, read_session, upgrade_to, upgrade_to_head
from db.models import EpisodeMetric, EvaluationEpisode, Run

pytestmark = pytest.mark.timeout(60)
LEASE_S = 30.0


def config(algorithm: str = "always", seed: int = 0) -> dict[str, Any]:
    from worker.config import RunConfig

    return RunConfig(algorithm=algorithm, seed=seed).model_dump(mode="json")


SUMMARY = {
    "return": -0.2,
    "cost": 0.2,
    "A_f": 0.5,
    "E_mpc": 0.06,
    "mpc_solves": 50.0,
    "mpc_time_s": 0.3,
    "wall_time_s": 2.0,
    "cost_std": 0.01,
    "A_f_std": 0.02,
    "E_mpc_std": 0.003,
    "outcome_ok": 2.0,
    "outcome_off_path": 1.0,
    "outcome_left_band": 0.0,
}
EVALUATION = {
    "action_selection": "greedy",
    "stale_prediction": "freeze",
    "summary_sets": ["test"],
    "models": {
        "final": {
            "test": {"n": 3.0, "cost": 0.2, "cost_std": 0.01, "cost_median": 0.19},
            "validation": {"n": 2.0, "cost": 0.25},
        }
    },
}


def evaluated(model: str, set_name: str, index: int, **changes: Any) -> dict[str, Any]:
    record = {
        "model": model,
        "set": set_name,
        "index": index,
        "return_": -0.2 - index / 100,
        "cost": 0.2 + index / 100,
        "A_f": 0.5,
        "E_mpc": 0.06,
        "mpc_solves": 50,
        "mpc_time_s": 0.3,
        "length": 100,
        "outcome": "ok",
    }
    record.update(changes)
    return record


def claimed(engine: Engine, algorithm: str = "always") -> queue.Lease:
    run_id = queue.enqueue(engine, config(algorithm))
    lease = queue.claim(engine, "w", lease_s=LEASE_S, run_id=run_id)
    assert lease is not None and lease.run_id == run_id
    return lease


def count(engine: Engine, table: type) -> int:
    with read_session(engine) as session:
        return int(session.scalar(select(func.count()).select_from(table)) or 0)


def test_complete_stores_summary_evaluation_and_its_episodes(engine: Engine) -> None:
    lease = claimed(engine)
    episodes = [evaluated("final", "test", i) for i in range(3)]
    episodes += [evaluated("final", "validation", i, outcome="off_path") for i in range(2)]
    episodes.append(evaluated("best", "test", 0, outcome="left_band", length=37))
    queue.complete(
        engine,
        lease,
        {**SUMMARY, "validation_cost": 0.25, "best_cost": 0.3},  # best_A_f etc. absent
        evaluation=EVALUATION,
        evaluation_episodes=episodes,
        batch=queue.MetricBatch(
            evaluations=[
                {"episode": 4, "env_step": 500, "eval_return": -0.3, "cost": 0.3, "A_f": 0.4,
                 "E_mpc": 0.07, "mpc_solves": 40, "mpc_time_s": 0.2, "validation_cost": 0.31}
            ]
        ),
    )  # fmt: skip
    with read_session(engine) as session:
        run = session.get(Run, lease.run_id)
        assert run is not None and run.status == "succeeded"
        assert run.summary is not None
        assert run.summary["outcome_off_path"] == 1.0 and run.summary["validation_cost"] == 0.25
        assert run.summary["best_cost"] == 0.3 and run.summary["best_A_f"] is None
        assert run.evaluation == EVALUATION
        rows = queries.list_evaluation_episodes(session, lease.run_id)
        assert [(r.model, r.set_name, r.start_index) for r in rows] == [
            ("best", "test", 0),
            ("final", "test", 0),
            ("final", "test", 1),
            ("final", "test", 2),
            ("final", "validation", 0),
            ("final", "validation", 1),
        ]
        best = rows[0]
        assert (best.outcome, best.length, best.attempt) == ("left_band", 37, lease.attempt)
        assert rows[3].return_ == pytest.approx(-0.22) and rows[3].mpc_solves == 50
        (metric,) = queries.list_episodes(session, lease.run_id)
        assert metric.eval_validation_cost == 0.31


def test_a_new_attempt_hides_the_old_evaluation_episodes(engine: Engine) -> None:
    lease = claimed(engine)
    queue.finish(
        engine,
        lease,
        queue.RunStatus.CANCELLED,
        summary=SUMMARY,
        evaluation=EVALUATION,
        evaluation_episodes=[evaluated("final", "x0", 0)],
    )
    queue.retry(engine, lease.run_id)
    with read_session(engine) as session:
        run = session.get(Run, lease.run_id)
        assert run is not None and run.summary is None and run.evaluation is None
    again = queue.claim(engine, "w", lease_s=LEASE_S)
    assert again is not None and again.attempt == 2
    with read_session(engine) as session:
        assert queries.list_evaluation_episodes(session, [lease.run_id]) == []
    queue.complete(engine, again, SUMMARY, evaluation_episodes=[evaluated("final", "x0", 0)])
    with read_session(engine) as session:
        (row,) = queries.list_evaluation_episodes(session, [lease.run_id, 999])
        assert row.attempt == 2
    assert count(engine, EvaluationEpisode) == 2  # the old attempt's row is kept for diagnosis
    queue.delete_run(engine, lease.run_id)
    assert count(engine, EvaluationEpisode) == 0


@pytest.mark.parametrize(
    ("evaluation", "episodes", "message"),
    [
        (
            {"models": {"final": {"test": {"cost": math.nan}}}},
            [],
            "evaluation.models.final.test.cost: nan",
        ),
        ({"values": [1.0, math.inf]}, [], r"evaluation.values.1: inf"),
        ({"when": object()}, [], "evaluation.when: object is not JSON"),
        (None, [evaluated("final", "test", 2, cost=math.nan)], "final/test/2: cost: nan"),
        (None, [evaluated("final", "test", 0, mpc_time_s=-math.inf)], "mpc_time_s: -inf"),
        (None, [evaluated("final", "test", 0, outcome="crashed")], "outcome"),
        (None, [evaluated("final", "test", -1)], "index"),
        (None, [evaluated("x" * 17, "test", 0)], "model"),
        (None, [{**evaluated("final", "test", 0), "E_mpc": None}], "E_mpc: missing"),
    ],
)
def test_non_finite_or_malformed_evaluation_writes_nothing(
    engine: Engine, evaluation: Any, episodes: list[dict[str, Any]], message: str
) -> None:
    lease = claimed(engine)
    good = [evaluated("final", "test", 1)]
    with pytest.raises(queue.NonFiniteMetric, match=message):
        queue.complete(
            engine,
            lease,
            SUMMARY,
            evaluation=evaluation,
            evaluation_episodes=good + episodes,
            batch=queue.MetricBatch(episodes=[{"episode": 0, "env_step": 5, "length": 5}]),
        )
    with read_session(engine) as session:
        run = session.get(Run, lease.run_id)
        assert run is not None and run.status == "running" and run.evaluation is None
    assert count(engine, EvaluationEpisode) == 0 and count(engine, EpisodeMetric) == 0


def test_a_duplicate_evaluated_episode_is_refused_by_the_schema(engine: Engine) -> None:
    from sqlalchemy.exc import IntegrityError

    lease = claimed(engine)
    with pytest.raises(IntegrityError):
        queue.complete(
            engine,
            lease,
            SUMMARY,
            evaluation_episodes=[evaluated("final", "test", 0), evaluated("final", "test", 0)],
        )
    assert queries_status(engine, lease.run_id) == "running"


def queries_status(engine: Engine, run_id: int) -> str:
    with read_session(engine) as session:
        return queries.get_run(session, run_id).status


def test_claim_by_id_takes_only_that_queued_run(engine: Engine) -> None:
    older = queue.enqueue(engine, config(seed=0))
    wanted = queue.enqueue(engine, config(seed=1))
    lease = queue.claim(engine, "w", lease_s=LEASE_S, run_id=wanted)
    assert lease is not None and lease.run_id == wanted and lease.attempt == 1
    assert queue.claim(engine, "w", lease_s=LEASE_S, run_id=wanted) is None  # running now
    assert queue.claim(engine, "w", lease_s=LEASE_S, run_id=999_999) is None
    assert queries_status(engine, older) == "queued"


def test_reevaluation_runs_point_at_their_source(engine: Engine) -> None:
    source = queue.enqueue(engine, config("ddqn"))
    reevaluation = queue.enqueue(engine, config("ddqn"), source_run_id=source)
    with read_session(engine) as session:
        run = session.get(Run, reevaluation)
        assert run is not None and run.source_run_id == source
    with pytest.raises(queue.RunNotFound):
        queue.enqueue(engine, config("ddqn"), source_run_id=999_999)
    with pytest.raises(ValueError, match="source_run_id"):
        queue.enqueue(engine, config("ddqn"), source_run_id=0)
    queue.delete_run(engine, source)
    with read_session(engine) as session:
        run = session.get(Run, reevaluation)
        assert run is not None and run.source_run_id is None  # ON DELETE SET NULL


def test_migrating_a_0002_database_keeps_its_runs(db_url: str) -> None:
    engine = make_engine(db_url)
    try:
        upgrade_to(engine, "0002")
        assert "evaluation_episodes" not in inspect(engine).get_table_names()
        with engine.begin() as connection:  # rows as revision 0002's code wrote them
            connection.execute(
                text(
                    "INSERT INTO runs (id, name, algorithm, config, rho_c, seed, tags, status, "
                    "cancel_requested, progress, attempt, max_attempts, created_at, log, "
                    "stopped_early, return_value, cost, a_f, e_mpc, mpc_solves, mpc_time_s, "
                    "wall_time_s, cost_std) VALUES (7, 'old', 'ddqn', :config, 0.01, 0, '[]', "
                    "'succeeded', false, 1.0, 1, 3, '2026-01-01 00:00:00', 'log', false, -0.6, "
                    "0.6, 0.5, 0.1, 50, 0.3, 9.0, 0.02)"
                ),
                {"config": '{"algorithm": "ddqn", "rho_c": 0.01, "seed": 0}'},
            )
            connection.execute(
                text(
                    "INSERT INTO episode_metrics (run_id, attempt, episode, env_step, "
                    "train_return, eval_cost) VALUES (7, 1, 0, 100, -0.7, 0.6)"
                )
            )
            connection.execute(
                text(
                    "INSERT INTO artifacts (run_id, attempt, kind, path, size_bytes, sha256, "
                    "created_at) VALUES (7, 1, 'final', 'artifacts/run-7/final.zip', 3, 'x', "
                    "'2026-01-01 00:00:00')"
                )
            )
        upgrade_to_head(engine)
        with read_session(engine) as session:
            run = session.get(Run, 7)
            assert run is not None and (run.name, run.status, run.cost) == ("old", "succeeded", 0.6)
            assert run.summary is not None and run.summary["cost_std"] == 0.02
            assert run.summary["outcome_ok"] is None and run.summary["best_cost"] is None
            assert run.evaluation is None and run.source_run_id is None
            assert [a.kind for a in run.artifacts] == ["final"]
            (metric,) = queries.list_episodes(session, 7)
            assert (metric.train_return, metric.eval_validation_cost) == (-0.7, None)
        # The new schema works on the migrated file: a re-evaluation of the old run.
        reevaluation = queue.enqueue(engine, config("ddqn"), source_run_id=7)
        lease = queue.claim(engine, "w", lease_s=LEASE_S, run_id=reevaluation)
        assert lease is not None
        queue.complete(engine, lease, SUMMARY, evaluation_episodes=[evaluated("final", "x0", 0)])
        assert count(engine, EvaluationEpisode) == 1
    finally:
        engine.dispose()

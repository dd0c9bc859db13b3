"""Studies executed by real ``empc worker`` processes: trials asked and told by the workers.

- a 6-trial ddqn study with a short budget (real training), completed by 2 workers on SQLite and
  on PostgreSQL, returning its best parameters; Optuna's own storage agrees with ours;
- a study built to prune (the test double ``tests.studies.doubles:quadratic``: a larger learning
  rate is worse at every step), which ends with pruned trials whose runs stopped early and kept
  their records.
"""

from __future__ import annotations

import pytest
from sqlalchemy import Engine

from db import queries, studies
from db.engine import read_session
from db.models import Run, Study
from tests.store.conftest import WorkerPool, wait_until
from tests.studies.conftest import DOUBLE
from worker.config.study import resolve_study, trial_config

# worker.runner.training.train with the heavy modules preloaded; a lease longer than a first Optuna use.
REAL_TRAINING = {
    "EMPC_TEST_RUN_FUNCTION": "",
    "EMPC_WORKER_PRELOAD_MODULES": '["worker.runner.training", "worker.empc.evaluation", '
    '"worker.empc.triggers", "worker.agents.learning"]',
    "EMPC_WORKER_LEASE_S": "30",
}
SHORT_DDQN = {
    "total_steps": 100,  # 4 episodes of 25 steps, one periodic evaluation (after episode 2)
    "eval_every_episodes": 2,
    "scenario": {"episode_duration_s": 5.0},
    "evaluation": {"validation_starts": 1, "test_starts": 1},
}


def _detail(engine: Engine, study_id: int) -> tuple[Study, list[studies.TrialView]]:
    with read_session(engine) as session:
        row = studies.get_study(session, study_id)
        return row, studies.trial_views(session, row)


def _finished(engine: Engine, study_id: int) -> bool:
    row, _ = _detail(engine, study_id)
    return row.status == "completed"


def _optuna_trials(engine: Engine, row: Study) -> list:
    import optuna

    url, kwargs = studies.optuna_storage_url(engine.url)
    storage = optuna.storages.RDBStorage(url, engine_kwargs=kwargs)
    try:
        return optuna.load_study(study_name=row.optuna_study_name, storage=storage).get_trials()
    finally:
        storage.engine.dispose()


@pytest.mark.slow
@pytest.mark.timeout(420)
def test_two_workers_complete_a_ddqn_study(engine: Engine, workers: WorkerPool) -> None:
    plan = resolve_study(
        {
            "algorithm": "ddqn",
            "rho_c": 0.01,
            "n_trials": 6,
            "parallel_trials": 2,
            "config": SHORT_DDQN,
            "hyperparameters": {"hidden_sizes": [32, 32], "learning_starts": 20},
            "search_space": {
                "learning_rate": {"low": 1e-4, "high": 1e-2},
                "gamma": {"low": 0.9, "high": 0.999},
                "exploration_final_eps": {},
            },
        }
    )
    assert plan.objective == "validation_cost"
    study_id = studies.create_study(engine, plan.as_dict(), trial_config)
    for _ in range(2):
        workers.start(1, env=REAL_TRAINING)
    wait_until(lambda: _finished(engine, study_id), 400, "the study to complete", 0.5)
    row, views = _detail(engine, study_id)
    assert row.trials_asked == 6 and [v.trial.number for v in views] == list(range(6))
    states = [v.trial.state for v in views]
    assert all(state in ("complete", "pruned") for state in states), states
    assert states.count("complete") >= 5  # the median pruner waits for 5 finished trials
    with read_session(engine) as session:
        runs = [session.get(Run, run_id) for v in views for run_id, _, _ in v.runs]
        assert all(run is not None and run.status == "succeeded" for run in runs)
        assert all(f"study:{study_id}" in run.tags for run in runs if run is not None)
        # Both workers ran trials, and the trials after the first two were asked by them.
        assert len({run.worker_id for run in runs if run is not None}) == 2
        best = studies.best_trial(session, views)
        assert best is not None and best.run_id is not None
        assert set(best.trial.params) == {"learning_rate", "gamma", "exploration_final_eps"}
        best_run = session.get(Run, best.run_id)
        assert best_run is not None and best_run.validation_cost == pytest.approx(best.trial.value)
        assert best.trial.value == min(
            v.trial.value
            for v in views
            if v.trial.state == "complete" and v.trial.value is not None
        )
        # The periodic evaluation was reported as an intermediate value (step: episode index 1).
        complete = [v.trial for v in views if v.trial.state == "complete"]
        assert all(set(trial.intermediate) == {"1"} for trial in complete)
        episodes = queries.list_episodes(session, best.run_id)
        assert len(episodes) == 4
    told = {t.number: (t.state.name, t.value) for t in _optuna_trials(engine, row)}
    assert len(told) == 6
    for view in views:
        state, value = told[view.trial.number]
        assert state == view.trial.state.upper()
        if state == "COMPLETE":
            assert value == pytest.approx(view.trial.value)


@pytest.mark.timeout(180)
@pytest.mark.parametrize("db_url", ["sqlite"], indirect=True)
def test_a_study_built_to_prune_ends_with_pruned_trials(
    engine: Engine, workers: WorkerPool
) -> None:
    plan = resolve_study(
        {
            "algorithm": "ddqn",
            "n_trials": 8,
            "parallel_trials": 1,  # one at a time: each trial is judged against finished ones
            "sampler": "random",
            "sampler_seed": 11,
            "pruner_startup_trials": 1,
            "config": {
                "total_steps": 1000,
                "eval_every_episodes": 1,
                "scenario": {"episode_duration_s": 20.0},
            },  # 10 episodes of 50 ms
            "search_space": {"learning_rate": {"low": 1e-4, "high": 1e-1}},
        }
    )
    study_id = studies.create_study(engine, plan.as_dict(), trial_config)
    workers.start(1, env={"EMPC_TEST_RUN_FUNCTION": DOUBLE, "EMPC_WORKER_LEASE_S": "30"})
    wait_until(lambda: _finished(engine, study_id), 150, "the study to complete", 0.2)
    row, views = _detail(engine, study_id)
    pruned = [v for v in views if v.trial.state == "pruned"]
    assert pruned, [(v.trial.state, v.trial.params) for v in views]
    assert all(v.trial.state in ("complete", "pruned") for v in views)
    with read_session(engine) as session:
        for view in pruned:
            ((run_id, status, _),) = view.runs
            assert run_id is not None
            run = session.get(Run, run_id)
            assert run is not None and status == "succeeded" and run.stopped_early
            assert "pruned" in run.tags
            assert view.trial.pruned_step is not None
            # It stopped soon after the evaluation that pruned it and kept what it reported.
            episodes = queries.list_episodes(session, run_id)
            assert view.trial.pruned_step + 1 <= len(episodes) < 10
            assert view.trial.value == pytest.approx(
                view.trial.intermediate[str(view.trial.pruned_step)]
            )
        completed = [v for v in views if v.trial.state == "complete"]
        for view in completed:
            completed_run = view.runs[0][0]
            assert completed_run is not None
            assert len(queries.list_episodes(session, completed_run)) == 10
    # Optuna's storage says the same.
    told = {t.number: t.state.name for t in _optuna_trials(engine, row)}
    assert [told[v.trial.number] for v in views] == [v.trial.state.upper() for v in views]

"""The Table I grid and its idempotent sweep planning (resume without redoing finished runs)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from sqlalchemy import select, update

from db.engine import make_engine, read_session, upgrade_to_head, write_session
from db.models import Run, RunStatus
from db.sweeps import sweep_status
from worker.cli.reproduce import plan_table_one
from worker.config import RunConfig
from worker.config.grids.planning import (
    BASELINE_SECONDS,
    BUDGETS,
    GRID_EVALUATION,
    PAPER_BUDGET_SECONDS,
    SHORT_GRID_EVALUATION,
    TABLE_ONE_LEARNERS,
    PlannedRun,
    expected_priority,
    planned_priority,
)
from worker.config.grids.robust import robust_runs
from worker.config.grids.table_one import TABLE_ONE_RHO_C, table_one_runs


def test_grid_covers_every_learner_rho_and_seed() -> None:
    planned = table_one_runs("paper", seeds=3)
    learners = Counter((p.config.algorithm, p.config.rho_c) for p in planned if "learner" in p.tags)
    assert set(learners) == {(a, r) for a in TABLE_ONE_LEARNERS for r in TABLE_ONE_RHO_C}
    assert set(learners.values()) == {3}
    names = [p.name for p in planned]
    assert len(names) == len(set(names)), "run names identify cells and must be unique"


def test_paper_budget_uses_paper_steps_and_short_is_small() -> None:
    paper = {p.config.algorithm: p.config.total_steps for p in table_one_runs("paper", 1)}
    assert paper["ddqn"] == 50_000 and paper["ppo_lstm"] == 100_000
    short = {p.config.algorithm: p.config.total_steps for p in table_one_runs("short", 1)}
    assert max(short[a] for a in TABLE_ONE_LEARNERS) <= 1000


def test_short_budget_scores_fewer_starts_and_paper_the_protocols_sets() -> None:
    for plan in (table_one_runs, robust_runs):
        paper = {
            (p.config.evaluation.validation_starts, p.config.evaluation.test_starts)
            for p in plan("paper", 1)
        }
        short = {
            (p.config.evaluation.validation_starts, p.config.evaluation.test_starts)
            for p in plan("short", 1)
        }
        assert paper == {(GRID_EVALUATION.validation_starts, GRID_EVALUATION.test_starts)}
        assert short == {
            (SHORT_GRID_EVALUATION.validation_starts, SHORT_GRID_EVALUATION.test_starts)
        }
    assert SHORT_GRID_EVALUATION.test_starts < GRID_EVALUATION.test_starts


def test_threshold_is_calibrated_over_several_values_per_rho() -> None:
    planned = [p for p in table_one_runs("paper", 1) if p.config.algorithm == "threshold"]
    per_rho = Counter(p.config.rho_c for p in planned)
    assert all(count >= 5 for count in per_rho.values())
    variants = {p.config.hyperparameters["variant"] for p in planned}
    assert variants == {"tracking_error", "state_deviation", "tracking_error_or_steps"}


def test_every_planned_config_round_trips_through_json() -> None:
    for p in table_one_runs("short", 2):
        assert RunConfig.model_validate(p.config.model_dump(mode="json")) == p.config


@pytest.mark.parametrize("budget", ["paper", "short"])
def test_bad_arguments_name_the_field(budget: str) -> None:
    with pytest.raises(ValueError, match="seeds"):
        table_one_runs(budget, seeds=0)
    with pytest.raises(ValueError, match="budget"):
        table_one_runs("huge", seeds=1)


def test_replanning_resumes_without_redoing_finished_runs(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'plan.sqlite3'}")
    upgrade_to_head(engine)
    first = plan_table_one(engine, "short", 1)
    total = len(table_one_runs("short", 1))
    assert len(first.created) == total and not first.kept

    # Pretend part of the grid ran: some succeeded, one failed, one was cancelled.
    ids = first.run_ids
    with write_session(engine) as session:
        session.execute(
            update(Run).where(Run.id.in_(ids[:5])).values(status=RunStatus.SUCCEEDED.value)
        )
        session.execute(update(Run).where(Run.id == ids[5]).values(status=RunStatus.FAILED.value))
        session.execute(
            update(Run).where(Run.id == ids[6]).values(status=RunStatus.CANCELLED.value)
        )

    second = plan_table_one(engine, "short", 1)
    assert second.sweep_id == first.sweep_id
    assert second.created == []
    assert sorted(second.requeued) == sorted(ids[5:7])
    assert len(second.kept) == total - 2
    counts = sweep_status(engine, first.sweep_id)
    assert counts["succeeded"] == 5 and counts["queued"] == total - 5
    engine.dispose()


def test_learners_are_planned_seed_by_seed_longest_first() -> None:
    from worker.config.grids.planning import TABLE_ONE_LEARNERS_LONGEST_FIRST
    from worker.config.grids.table_one import TABLE_ONE_RHO_C

    learners = [p.config for p in table_one_runs("paper", 3) if "learner" in p.tags]
    per_round = len(TABLE_ONE_LEARNERS_LONGEST_FIRST) * len(TABLE_ONE_RHO_C)
    # Every cell gets seed s before any cell gets seed s + 1 (the order of creation).
    assert [c.seed for c in learners] == [s for s in range(3) for _ in range(per_round)]
    first_round = [c.algorithm for c in learners[:per_round]]
    assert first_round == [a for a in TABLE_ONE_LEARNERS_LONGEST_FIRST for _ in TABLE_ONE_RHO_C]


def test_priorities_follow_seed_rounds_then_expected_durations() -> None:
    for budget in BUDGETS:
        planned = table_one_runs(budget, 3)
        assert all(p.priority == planned_priority(p.config) for p in planned)
        seed_zero = [p for p in planned if p.config.seed == 0]
        learners = [p.priority for p in seed_zero if "learner" in p.tags]
        baselines = [p.priority for p in seed_zero if "baseline" in p.tags]
        assert len(learners) + len(baselines) == len(seed_zero)
        assert min(learners) > max(baselines), budget
        by_algorithm = {p.config.algorithm: p.priority for p in seed_zero}
        assert by_algorithm["ppo_lstm"] > by_algorithm["lstdq"], budget
        # Every run of seed s is claimed before any run of seed s + 1: a stopped grid keeps
        # every cell at the same number of seeds.
        for seed in (1, 2):
            earlier = min(p.priority for p in planned if p.config.seed == seed - 1)
            later = max(p.priority for p in planned if p.config.seed == seed)
            assert earlier > later, (budget, seed)
    paper = {p.config.algorithm: p.priority for p in table_one_runs("paper", 1)}
    assert paper["ppo_lstm"] == expected_priority(
        next(p.config for p in table_one_runs("paper", 1) if p.config.algorithm == "ppo_lstm")
    )
    assert paper["ppo_lstm"] == round(PAPER_BUDGET_SECONDS["ppo_lstm"]) == 510
    assert paper["always"] == paper["threshold"] == round(BASELINE_SECONDS)
    # The measured order, longest first (what claiming by priority follows).
    assert sorted(TABLE_ONE_LEARNERS, key=lambda a: -paper[a]) == [
        "ppo_lstm",
        "ddqn_lstm_per",
        "sac",
        "ppo",
        "ddqn",
        "lstdq",
    ]


def test_priorities_do_not_change_names_or_configs() -> None:
    for planned in table_one_runs("paper", 2):
        again = PlannedRun(name=planned.name, config=planned.config, tags=planned.tags)
        assert again == planned  # the priority is derived from the config alone


def test_planned_priorities_reach_the_queued_runs(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'plan.sqlite3'}")
    upgrade_to_head(engine)
    plan = plan_table_one(engine, "paper", 1)
    with read_session(engine) as session:
        stored = dict(
            session.execute(select(Run.name, Run.priority).where(Run.id.in_(plan.run_ids))).all()
        )
    assert stored == {p.name: p.priority for p in table_one_runs("paper", 1)}
    engine.dispose()

"""The extended grid (beyond Table I): rho_c sweep, steps-since-event ablation, robustness."""

from __future__ import annotations

import argparse
import itertools
import math
from collections import Counter
from pathlib import Path

import pytest

from db.engine import make_engine, read_session, upgrade_to_head
from db.models import Sweep
from worker.cli.reproduce import add_arguments, plan_grid, sweep_name
from worker.config import RunConfig
from worker.config.grids import grid_runs, reproduce_sweep_name
from worker.config.grids.extended import (
    ABLATION_LEARNERS,
    EXTENDED_PERIODS,
    EXTENDED_RHO_C,
    extended_runs,
)
from worker.config.grids.planning import EXTENDED_DEFAULT_LEARNERS
from worker.config.grids.table_one import TABLE_ONE_RHO_C, table_one_runs


def test_rho_grid_is_zero_plus_half_decades_containing_table_one() -> None:
    assert EXTENDED_RHO_C[0] == 0.0 and len(EXTENDED_RHO_C) == 8
    assert set(TABLE_ONE_RHO_C) <= set(EXTENDED_RHO_C)
    logs = [math.log10(r) for r in EXTENDED_RHO_C[1:]]
    assert logs[0] == pytest.approx(-4) and logs[-1] == pytest.approx(-1)
    steps = [b - a for a, b in itertools.pairwise(logs)]
    assert all(step == pytest.approx(0.5, abs=2e-3) for step in steps)


def test_rho_sweep_covers_learners_and_baselines_at_every_rho() -> None:
    planned = extended_runs("paper", seeds=3)
    sweep = [p for p in planned if "rho-sweep" in p.tags]
    learners = Counter((p.config.algorithm, p.config.rho_c) for p in sweep if "learner" in p.tags)
    expected = {(a, r) for a in EXTENDED_DEFAULT_LEARNERS for r in EXTENDED_RHO_C}
    assert set(learners) == expected and set(learners.values()) == {3}
    periods = Counter(
        (p.config.hyperparameters["period_steps"], p.config.rho_c)
        for p in sweep
        if p.config.algorithm == "periodic"
    )
    assert set(periods) == {(k, r) for k in EXTENDED_PERIODS for r in EXTENDED_RHO_C}
    assert {p.config.rho_c for p in sweep if p.config.algorithm == "always"} == set(EXTENDED_RHO_C)


def test_ablation_pairs_each_non_recurrent_learner_with_its_control() -> None:
    ablation = [p for p in extended_runs("paper", seeds=2) if "ablation" in p.tags]
    planned = [p for p in ablation if "learner" in p.tags]
    always = {p.config.rho_c for p in ablation if p.config.algorithm == "always"}
    assert always == set(TABLE_ONE_RHO_C) & set(EXTENDED_RHO_C), "one run serves both parts"
    pairs = Counter(
        (
            p.config.algorithm,
            p.config.rho_c,
            p.config.seed,
            p.config.observation.steps_since_event,
        )
        for p in planned
    )
    assert set(pairs) == {
        (a, r, s, o)
        for a in ABLATION_LEARNERS
        for r in TABLE_ONE_RHO_C
        for s in (0, 1)
        for o in (False, True)
    }
    assert set(pairs.values()) == {1}
    for p in planned:  # the report reads the flag back from the name
        assert ("[k-obs," in p.name) == p.config.observation.steps_since_event


def test_every_extended_run_is_robustly_evaluated_and_round_trips() -> None:
    planned = extended_runs("short", seeds=2)
    names = [p.name for p in planned]
    assert len(names) == len(set(names))
    for p in planned:
        assert p.config.eval_random_episodes == 20 and "rand20" in p.name
        assert RunConfig.model_validate(p.config.model_dump(mode="json")) == p.config
    # Table I is unchanged: no randomised episodes, no observation flag.
    assert all(p.config.eval_random_episodes == 0 for p in table_one_runs("short", 1))


def test_names_are_stable_and_a_shared_cell_is_planned_once() -> None:
    first = [p.name for p in extended_runs("paper", 3)]
    assert first == [p.name for p in extended_runs("paper", 3)]
    assert "ddqn_lstm_per[rand20] rho_c=0.000316 seed=2" in first
    assert "periodic[k5,rand20] rho_c=0.1 seed=0" in first
    assert "ppo[k-obs,rand20] rho_c=0.01 seed=0" in first
    # ddqn in the rho sweep shares its rho_c = 0 control cells with the ablation.
    with_ddqn = extended_runs("paper", 1, ("ddqn",))
    names = [p.name for p in with_ddqn]
    assert len(names) == len(set(names)) and names.count("ddqn[rand20] rho_c=0 seed=0") == 1


def test_paper_budget_counts() -> None:
    # 8 rho_c x (always + 3 periodic + 2 learners x 3 seeds)
    # + 3 rho_c x (4 learners x 3 seeds x with/without + always), the 3 always runs shared
    assert len(extended_runs("paper", 3)) == 8 * (1 + 3 + 2 * 3) + 3 * (4 * 3 * 2 + 1) - 3 == 152
    assert len(extended_runs("paper", 1)) == 8 * (1 + 3 + 2) + 3 * (4 * 2 + 1) - 3 == 72


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"budget": "huge"}, "budget"),
        ({"seeds": 0}, "seeds"),
        ({"learners": ()}, "learners"),
        ({"learners": ("always",)}, "learners"),
        ({"learners": ("ddqn", "ddqn")}, "learners"),
    ],
)
def test_bad_arguments_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        extended_runs(**kwargs)  # type: ignore[arg-type]


def test_grid_names_and_cli_defaults_keep_table_one() -> None:
    assert reproduce_sweep_name("table1", "paper") == sweep_name("paper")
    assert sweep_name("short") == "Reproduce Table I (short budget)"
    assert reproduce_sweep_name("extended", "paper") == "Reproduce extended grid (paper budget)"
    reversed_default = tuple(reversed(EXTENDED_DEFAULT_LEARNERS))
    assert reproduce_sweep_name("extended", "short", reversed_default) == reproduce_sweep_name(
        "extended", "short"
    )
    assert reproduce_sweep_name("extended", "short", ("ppo", "ddqn")).endswith(
        ", learners ddqn,ppo)"
    )
    with pytest.raises(ValueError, match="grid"):
        grid_runs("table2")
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    defaults = parser.parse_args([])
    assert defaults.grid == "table1" and defaults.learners == EXTENDED_DEFAULT_LEARNERS
    chosen = parser.parse_args(["--grid", "extended", "--learners", "ddqn, ppo"])
    assert chosen.learners == ("ddqn", "ppo")
    with pytest.raises(SystemExit):
        parser.parse_args(["--learners", "periodic"])


def test_extended_sweep_resumes_beside_table_one(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'plan.sqlite3'}")
    upgrade_to_head(engine)
    table_one = plan_grid(engine, "table1", "short", 1)
    extended = plan_grid(engine, "extended", "short", 1)
    assert extended.sweep_id != table_one.sweep_id
    assert len(extended.created) == len(extended_runs("short", 1))
    again = plan_grid(engine, "extended", "short", 1)
    assert again.sweep_id == extended.sweep_id and again.created == [] and not again.requeued
    engine.dispose()


def test_more_seeds_grow_the_sweep_without_redoing_a_seed(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'grow.sqlite3'}")
    upgrade_to_head(engine)
    one = plan_grid(engine, "extended", "short", 1)
    three = plan_grid(engine, "extended", "short", 3)
    assert three.sweep_id == one.sweep_id
    assert sorted(three.kept) == sorted(one.created), "seed 0's runs are kept, not re-planned"
    assert len(three.run_ids) == len(extended_runs("short", 3))
    with read_session(engine) as session:
        sweep = session.get(Sweep, one.sweep_id)
        assert sweep is not None and sweep.grid["seeds"] == 3
    # planning fewer seeds again adds nothing and keeps the larger description
    back = plan_grid(engine, "extended", "short", 1)
    assert back.created == [] and sorted(back.kept) == sorted(one.created)
    with read_session(engine) as session:
        sweep = session.get(Sweep, one.sweep_id)
        assert sweep is not None and sweep.grid["seeds"] == 3
    engine.dispose()


@pytest.mark.timeout(120)
def test_baselines_evaluate_the_randomised_episodes_they_are_asked_for() -> None:
    from worker.config import MPCConfig, ScenarioConfig
    from worker.config.sink import MemorySink
    from worker.runner.training import train

    config = RunConfig(
        algorithm="always",
        eval_random_episodes=2,
        scenario=ScenarioConfig(episode_duration_s=1.0),
        mpc=MPCConfig(compile=False),
    )
    sink = MemorySink()
    train(config, sink)
    assert len(sink.evaluations) == 1 + 2

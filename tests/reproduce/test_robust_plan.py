"""The robust grid (safe learned triggering) and the grid registry."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from db.engine import make_engine, upgrade_to_head
from worker.cli.reproduce import plan_grid, preview_grid
from worker.config import RunConfig
from worker.config.grids import (
    API_GRID_NAMES,
    GRID_NAMES,
    GRIDS,
    get_grid,
    grid_runs,
    plan_sweep,
    reproduce_grid_description,
    reproduce_sweep_name,
)
from worker.config.grids.planning import (
    SHORT_GRID_EVALUATION,
    TABLE_ONE_LEARNERS,
    TABLE_ONE_LEARNERS_LONGEST_FIRST,
)
from worker.config.grids.robust import ROBUST_GUARD, ROBUST_RHO_C, SAFE_ARM_TAG, robust_runs
from worker.config.grids.table_one import table_one_runs
from worker.config.grids.tradeoff import TRADEOFF_RHO_C, tradeoff_runs
from worker.config.methods import method_parts

ROOT = Path(__file__).resolve().parents[2]


def _learners(planned: list) -> list:
    return [p for p in planned if "learner" in p.tags]


def test_safe_arm_covers_every_learner_rho_and_seed() -> None:
    planned = robust_runs("paper", seeds=3)
    cells = Counter((p.config.algorithm, p.config.rho_c) for p in _learners(planned))
    assert set(cells) == {(a, r) for a in TABLE_ONE_LEARNERS for r in ROBUST_RHO_C}
    assert set(cells.values()) == {3}
    names = [p.name for p in planned]
    assert len(names) == len(set(names))


def test_safe_arm_configuration() -> None:
    for planned in _learners(robust_runs("paper", 1)):
        config = planned.config
        assert SAFE_ARM_TAG in planned.tags and "robust" in planned.tags
        assert config.observation.kind == "features" and config.observation.normalize
        assert config.guard == ROBUST_GUARD and config.guard.enabled
        assert config.scenario.train_initial_state_noise == config.scenario.initial_state_noise
        assert config.evaluation.validation_starts > 0 and config.evaluation.test_starts > 0
        parts = method_parts(config.algorithm, config.model_dump(mode="json"))
        assert parts["observation"] == "features+norm"
        # The stored config round-trips (the worker rebuilds it from JSON).
        assert RunConfig.model_validate(config.model_dump(mode="json")) == config


def test_paper_arm_is_the_table_one_grid() -> None:
    """The robust comparison's paper arm is Table I's learner runs at the same rho_c: the
    robust grid plans no learner run Table I already has, and its baselines are Table I's."""
    table_one = {p.name: p.config for p in table_one_runs("paper", 2)}
    robust = robust_runs("paper", 2)
    assert not {p.name for p in _learners(robust)} & set(table_one)
    for planned in robust:
        if "baseline" in planned.tags:
            assert table_one[planned.name] == planned.config, planned.name
    paper_arm = [
        name
        for name, config in table_one.items()
        if config.algorithm in TABLE_ONE_LEARNERS and config.rho_c in ROBUST_RHO_C
    ]
    assert len(paper_arm) == len(_learners(robust))


def test_learners_are_planned_seed_major_longest_first() -> None:
    learners = _learners(robust_runs("paper", 2))
    per_seed = len(TABLE_ONE_LEARNERS) * len(ROBUST_RHO_C)
    assert [p.config.seed for p in learners] == [0] * per_seed + [1] * per_seed
    first = [p.config.algorithm for p in learners[:per_seed]]
    assert first == [a for a in TABLE_ONE_LEARNERS_LONGEST_FIRST for _ in ROBUST_RHO_C]


def test_registry_dispatch_names_and_descriptions() -> None:
    assert tuple(GRIDS) == GRID_NAMES and "robust" in GRID_NAMES
    assert reproduce_sweep_name("robust", "paper") == "Reproduce robust grid (paper budget)"
    assert reproduce_sweep_name("table1", "short") == "Reproduce Table I (short budget)"
    description = reproduce_grid_description("robust", "paper", 5)
    assert description["kind"] == "robust" and description["seeds"] == 5
    assert description["safe_arm"]["guard"]["max_steps_since_event"] == 5
    assert [p.name for p in grid_runs("robust", "short", 1)] == [
        p.name for p in robust_runs("short", 1)
    ]
    planned = plan_sweep("robust", "short", 2)
    assert planned.name == reproduce_sweep_name("robust", "short")
    assert planned.description == reproduce_grid_description("robust", "short", 2)
    assert [p.name for p in planned.runs] == [p.name for p in robust_runs("short", 2)]
    with pytest.raises(ValueError, match="grid: must be one of"):
        get_grid("table2")
    with pytest.raises(ValueError, match="budget"):
        robust_runs("huge", 1)
    with pytest.raises(ValueError, match="seeds"):
        robust_runs("paper", 0)


def test_short_robust_grid_is_small_and_plans_idempotently(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'grid.sqlite3'}")
    upgrade_to_head(engine)
    preview = preview_grid(engine, "robust", "short", 1)
    assert preview.sweep_id is None and len(preview.new) == len(robust_runs("short", 1))
    first = plan_grid(engine, "robust", "short", 1)
    again = plan_grid(engine, "robust", "short", 1)
    assert again.sweep_id == first.sweep_id and not again.created
    assert sorted(again.kept) == sorted(first.created)
    grown = plan_grid(engine, "robust", "short", 2)
    assert len(grown.created) == len(TABLE_ONE_LEARNERS) * len(ROBUST_RHO_C)
    assert max(p.config.total_steps for p in _learners(robust_runs("short", 1))) <= 1000


def test_grids_doc_states_the_planned_safe_arm() -> None:
    text = (ROOT / "docs" / "grids.md").read_text()
    assert f"guard.max_steps_since_event = {ROBUST_GUARD.max_steps_since_event}" in text
    assert f"guard.max_tracking_error_m = {ROBUST_GUARD.max_tracking_error_m:g}" in text
    rhos = " and ".join(f"{r:g}" for r in ROBUST_RHO_C)
    assert f"rho_c {rhos}" in text
    for name in GRID_NAMES:
        assert f"## `{name}`" in text, f"docs/grids.md describes the {name} grid"
    assert "(" + ", ".join(f"{r:g}" for r in TRADEOFF_RHO_C[:-1]) + " and" in text


def _best_safe_config(rho_c: float = 0.01) -> RunConfig:
    return next(
        p.config
        for p in _learners(robust_runs("paper", 1))
        if p.config.algorithm == "ppo_lstm" and p.config.rho_c == rho_c
    )


def test_tradeoff_grid_sweeps_one_configuration_over_the_missing_rho() -> None:
    base = _best_safe_config()
    assert set(TRADEOFF_RHO_C).isdisjoint(ROBUST_RHO_C) and min(TRADEOFF_RHO_C) > 0.001
    planned = tradeoff_runs(base, "paper", 2)
    learners = _learners(planned)
    assert {(p.config.rho_c, p.config.seed) for p in learners} == {
        (r, s) for r in TRADEOFF_RHO_C for s in (0, 1)
    }
    for p in learners:
        # everything but rho_c and seed is the given configuration
        same = p.config.model_dump(mode="json") | {"rho_c": base.rho_c, "seed": base.seed}
        assert same == base.model_dump(mode="json")
        assert "tradeoff" in p.tags
    # the points at the robust grid's rho_c are that grid's runs: the same names
    at_robust = {
        p.name for p in _learners(robust_runs("paper", 2)) if p.config.algorithm == "ppo_lstm"
    }
    renamed = {
        p.name.replace(f"rho_c={p.config.rho_c:g}", f"rho_c={base.rho_c:g}") for p in learners
    }
    assert renamed <= at_robust
    baselines = {p.config.rho_c for p in planned if "baseline" in p.tags}
    assert baselines == set(TRADEOFF_RHO_C)
    short = tradeoff_runs(base, "short", 1)
    assert all(p.config.total_steps <= 1000 for p in _learners(short))
    # the short budget scores every run (learners and baselines) on its smaller start sets
    starts = {
        (p.config.evaluation.validation_starts, p.config.evaluation.test_starts) for p in short
    }
    assert starts == {(SHORT_GRID_EVALUATION.validation_starts, SHORT_GRID_EVALUATION.test_starts)}


def test_tradeoff_grid_needs_a_learned_config_and_is_cli_only() -> None:
    base = _best_safe_config()
    sweep = plan_sweep("tradeoff", "paper", 1, config=base)
    assert sweep.name == (
        "Reproduce trade-off grid of "
        "ppo_lstm[features,norm,guard=k5+e0.1,train-noise,v20t50] (paper budget)"
    )
    assert sweep.description["config"] == base.model_dump(mode="json")
    with pytest.raises(ValueError, match="config: the tradeoff grid is of one configuration"):
        plan_sweep("tradeoff", "paper", 1)
    with pytest.raises(ValueError, match="config: the robust grid takes no configuration"):
        plan_sweep("robust", "paper", 1, config=base)
    baseline = RunConfig(algorithm="periodic", hyperparameters={"period_steps": 2})
    with pytest.raises(ValueError, match="config: a trade-off sweep is of a learned"):
        tradeoff_runs(baseline)
    assert "tradeoff" in GRID_NAMES and "tradeoff" not in API_GRID_NAMES


def test_reproduce_cli_plans_the_tradeoff_grid_from_a_config_file(tmp_path: Path) -> None:
    import json
    import os
    import subprocess
    import sys

    config_file = tmp_path / "best.json"
    config_file.write_text(json.dumps(_best_safe_config().model_dump(mode="json")))
    env = {**os.environ, "EMPC_DATA_DIR": str(tmp_path / "data")}
    command = [sys.executable, "-m", "worker.cli", "reproduce", "--grid", "tradeoff", "--dry-run"]
    with_config = subprocess.run(
        [*command, "--config", str(config_file), "--budget", "short", "--seeds", "1"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        check=False,
    )
    assert with_config.returncode == 0, with_config.stderr
    preview = json.loads(with_config.stdout)
    assert preview["planned"] == len(tradeoff_runs(_best_safe_config(), "short", 1))
    assert preview["name"].startswith("Reproduce trade-off grid of ppo_lstm[")
    without = subprocess.run(
        command, capture_output=True, text=True, env=env, cwd=ROOT, check=False
    )
    assert without.returncode == 2 and "config: the tradeoff grid" in without.stderr

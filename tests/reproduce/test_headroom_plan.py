"""The headroom grid: the oracle, the nominal lookahead and the imitation learner at every rho_c
of the trade-off curve, beside the calibrated baselines, under the robust protocol."""

from __future__ import annotations

from collections import Counter

import pytest

from worker.config.grids import GRIDS, grid_runs
from worker.config.grids.headroom import (
    HEADROOM_RHO_C,
    LOOKAHEAD_SECONDS_PER_EPISODE,
    ORACLE_BUDGET_SECONDS,
    ORACLE_EPISODES,
    headroom_runs,
    oracle_passes,
)
from worker.config.grids.planning import GRID_EVALUATION
from worker.config.grids.robust import ROBUST_GUARD, ROBUST_RHO_C, SAFE_ARM_TAG, robust_runs
from worker.config.grids.tradeoff import TRADEOFF_RHO_C


def test_every_rho_of_the_tradeoff_curve_has_oracle_nominal_and_five_imitation_seeds() -> None:
    assert set(HEADROOM_RHO_C) == {*ROBUST_RHO_C, *TRADEOFF_RHO_C} >= {0.001, 0.01}
    planned = headroom_runs()
    names = [p.name for p in planned]
    assert len(names) == len(set(names))
    lookaheads = Counter(
        (p.config.rho_c, p.config.hyperparameters["model"])
        for p in planned
        if p.config.algorithm == "lookahead"
    )
    assert lookaheads == {(r, m): 1 for r in HEADROOM_RHO_C for m in ("plant", "nominal")}
    imitation = Counter(
        (p.config.rho_c, p.config.seed) for p in planned if p.config.algorithm == "imitation"
    )
    assert imitation == {(r, s): 1 for r in HEADROOM_RHO_C for s in range(5)}
    for p in planned:
        assert p.config.evaluation == GRID_EVALUATION and "headroom" in p.tags, p.name
        if p.config.algorithm == "lookahead":
            assert not p.config.guard.enabled  # a bound over every trigger, and its deployable twin
            oracle = p.config.hyperparameters["model"] == "plant"
            assert ("oracle" in p.tags) is oracle
            assert p.config.hyperparameters["passes"] == (oracle_passes() if oracle else 1)
            assert "model=plant" in p.name if oracle else "model=nominal" in p.name
        if p.config.algorithm == "imitation":
            typed = p.config.typed_hyperparameters()
            assert typed.teacher.kind == "lookahead" and typed.teacher.model == "plant"
            assert {"learner", SAFE_ARM_TAG} <= set(p.tags)
            assert p.config.guard == ROBUST_GUARD
            assert p.config.observation.kind == "features" and p.config.observation.normalize
            assert p.config.scenario.train_initial_state_noise is not None


def test_the_baselines_are_the_robust_grids_at_its_rho() -> None:
    robust = {p.name: p.config for p in robust_runs("paper", 1) if "baseline" in p.tags}
    shared = [
        p
        for p in headroom_runs("paper", 1)
        if "baseline" in p.tags and p.config.rho_c in ROBUST_RHO_C
    ]
    assert shared and all(robust[p.name] == p.config for p in shared)


def test_the_oracle_has_the_most_passes_within_its_budget() -> None:
    passes = oracle_passes()
    assert LOOKAHEAD_SECONDS_PER_EPISODE[passes] * ORACLE_EPISODES <= ORACLE_BUDGET_SECONDS
    more = passes + 1
    assert more not in LOOKAHEAD_SECONDS_PER_EPISODE or (
        LOOKAHEAD_SECONDS_PER_EPISODE[more] * ORACLE_EPISODES > ORACLE_BUDGET_SECONDS
    )
    assert oracle_passes(1e9) == max(LOOKAHEAD_SECONDS_PER_EPISODE)
    with pytest.raises(ValueError, match="budget_seconds"):
        oracle_passes(1.0)


def test_lookaheads_are_claimed_before_the_baselines_and_the_grid_is_registered() -> None:
    planned = headroom_runs("paper", 1)
    oracle = next(p for p in planned if "oracle" in p.tags)
    baseline = next(p for p in planned if "baseline" in p.tags)
    assert oracle.priority > baseline.priority
    assert "headroom" in GRIDS
    assert [p.name for p in grid_runs("headroom", "short", 1)] == [
        p.name for p in headroom_runs("short", 1)
    ]

"""``robust``: the safe learned-trigger arm (features observation, normalisation, guard,
randomised training starts) against calibrated baselines under the robust protocol."""

from __future__ import annotations

from typing import Any

from worker.config import GuardConfig, ObservationConfig, ScenarioConfig
from worker.config.grids.planning import (
    DEFAULT_GRID_SEEDS,
    LEARNER_TAG,
    Grid,
    GridRequest,
    PlannedRun,
    baselines_and_learners,
    describe_learner_grid,
)

ROBUST_TAG = "robust"  # tag of every run of the robust grid
SAFE_ARM_TAG = "safe-arm"  # its learners: features + normalisation + guard + randomised starts
ROBUST_RHO_C: tuple[float, ...] = (0.001, 0.01)
# The guard of the safe arm, fixed before any run was scored: never keep a plan past the MPC
# horizon (5 steps: past it the car coasts on a frozen prediction), and solve once the car is
# 0.1 m off the path (e^2 = 0.01, the middle of the calibrated thresholds). With it, a policy
# that never asks for a solve is itself a guarded threshold rule; a learner can only add solves.
ROBUST_GUARD = GuardConfig(max_steps_since_event=5, max_tracking_error_m=0.1)
ROBUST_OBSERVATION = ObservationConfig(kind="features", normalize=True)


def safe_arm_settings() -> dict[str, Any]:
    """The RunConfig fields of the safe arm: the features observation, normalised; the guard;
    training from randomised starts drawn like the evaluation starts (x0 + the same noise)."""
    noise = ScenarioConfig().initial_state_noise
    return {
        "observation": ROBUST_OBSERVATION,
        "guard": ROBUST_GUARD,
        "scenario": ScenarioConfig(train_initial_state_noise=noise),
    }


def robust_runs(budget: str = "paper", seeds: int = DEFAULT_GRID_SEEDS) -> list[PlannedRun]:
    """The robust grid: the safe arm of every learner x ``ROBUST_RHO_C`` x seeds, and the
    calibrated baselines (always, periods 1..8, thresholds, guarded thresholds) at those rho_c.

    Every run follows the robust protocol (x0, 20 validation, 50 test starts). The comparison's
    other arm, the learners with the paper's observation and no guard, is the Table I grid's
    learner runs at the same rho_c (identical configs, so they are never trained twice); the
    report reads both sweeps. Learners are planned seed-major, longest first, as in Table I.
    """
    return baselines_and_learners(
        ROBUST_RHO_C, budget, seeds, ROBUST_TAG, (LEARNER_TAG, SAFE_ARM_TAG), **safe_arm_settings()
    )


def _describe_robust(request: GridRequest) -> dict[str, Any]:
    return describe_learner_grid(
        "robust",
        request,
        ROBUST_RHO_C,
        safe_arm={key: value.model_dump(mode="json") for key, value in safe_arm_settings().items()},
        paper_arm="the table1 grid's learner runs at the same rho_c",
    )


GRID = Grid(
    "robust",
    "robust grid",
    "safe learned triggering: every learner with features, normalisation, guard and "
    "randomised training starts at rho_c {0.001, 0.01}, calibrated baselines (beyond "
    "the paper; its paper-observation arm is the table1 grid)",
    lambda request: robust_runs(request.budget, request.seeds),
    _describe_robust,
)

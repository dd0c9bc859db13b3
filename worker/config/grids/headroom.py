"""``headroom``: the oracle, the deployable lookahead and the imitation learner at every rho_c of
the trade-off curve, beside the calibrated baselines (issue 29, beyond the paper).

- **The oracle**: the plant lookahead (clairvoyant: a bound, never deployable) with the most
  passes whose evaluation fits ``ORACLE_BUDGET_SECONDS`` per run (``oracle_passes``). The
  report's headroom at a rho_c is the best calibrated rule's test cost minus the oracle's.
- **The deployable lookahead**: the nominal lookahead, one pass (the MPC's own model from the
  measured state; unlimited computation per decision that rho_c does not charge).
- **The imitation learner**: DAgger on the plant lookahead teacher, with the robust grid's safe
  arm settings (features observation, normalised, the guard, randomised training starts), at
  ``DEFAULT_GRID_SEEDS`` seeds. At run time it is one forward pass.

Both lookaheads run without the guard and with the default base rule (e^2 > 0.0025, the rule
calibrated at rho_c = 0.01), fixed before any run of the grid was scored. Every run follows the
robust protocol (x0, 20 validation, 50 test starts); names are the stable run names of every
grid, so planning again resumes the sweep.
"""

from __future__ import annotations

from typing import Any

from worker.config import RunConfig
from worker.config.algorithms import ALGORITHMS
from worker.config.grids.planning import (
    DEFAULT_GRID_SEEDS,
    GRID_TEST_STARTS,
    GRID_VALIDATION_STARTS,
    LEARNER_TAG,
    SEED_ROUND_PRIORITY_STRIDE,
    Grid,
    GridRequest,
    PlannedRun,
    calibrated_baselines,
    check_budget_and_seeds,
    learner_budget,
    robust_protocol_run,
)
from worker.config.grids.robust import ROBUST_RHO_C, SAFE_ARM_TAG, safe_arm_settings
from worker.config.grids.tradeoff import TRADEOFF_RHO_C

HEADROOM_TAG = "headroom"  # tag of every run of the headroom grid
ORACLE_TAG = "oracle"  # the plant lookahead: a bound
DEPLOYABLE_LOOKAHEAD_TAG = "nominal-lookahead"
IMITATION_TAG = "imitation"
# Every rho_c of the trade-off curve: the robust grid's two and the trade-off grid's others.
HEADROOM_RHO_C: tuple[float, ...] = tuple(sorted((*ROBUST_RHO_C, *TRADEOFF_RHO_C)))

# The oracle's budget: wall seconds of one oracle run (one rho_c: x0 + 20 validation + 50 test
# episodes) on the 2-core development machine: one hour, so that the five rho_c take five
# worker-hours, about the Table I grid's learners at one seed.
ORACLE_BUDGET_SECONDS = 3_600.0
# Measured wall seconds of one unguarded plant-lookahead episode (99 decisions, rollouts to the
# episode's end, base e^2 > 0.0025, rho_c = 0.01) per number of passes, on that machine shared
# with other jobs (load average about 15): one pass 16 s, the mean of 1,683 decisions over 17
# episodes (x0, 7 validation and 8 test starts; 159 ms per decision, median 1.4 ms: the mean is
# the IPOPT fallbacks of skip branches that drift). Two passes: 2.3 s per decision over the first
# 5 decisions of the x0 episode (5,860 simulated steps per decision against 51); the simulated
# steps fall with the square of the steps left, to about 0.28 of that over an episode, so at
# least 64 s per episode (the first decisions' rate; the fallbacks of later ones add to it).
LOOKAHEAD_SECONDS_PER_EPISODE: dict[int, float] = {1: 16.0, 2: 64.0}
ORACLE_EPISODES = 1 + GRID_VALIDATION_STARTS + GRID_TEST_STARTS


def oracle_passes(budget_seconds: float = ORACLE_BUDGET_SECONDS) -> int:
    """The most passes whose oracle run (``ORACLE_EPISODES`` episodes) fits the budget."""
    fitting = [
        passes
        for passes, seconds in LOOKAHEAD_SECONDS_PER_EPISODE.items()
        if seconds * ORACLE_EPISODES <= budget_seconds
    ]
    if not fitting:
        raise ValueError("budget_seconds: not even a one-pass oracle fits")
    return max(fitting)


def _lookahead_run(
    rho_c: float, hyperparameters: dict[str, Any], tag: str, budget: str
) -> PlannedRun:
    run = robust_protocol_run(
        "lookahead", rho_c, 0, hyperparameters, (tag,), grid_tag=HEADROOM_TAG, budget=budget
    )
    # A lookahead is no 5-second baseline: claim it by its measured time (longest first).
    passes = int(hyperparameters.get("passes", 1))
    episodes = 1 + run.config.evaluation.validation_starts + run.config.evaluation.test_starts
    seconds = LOOKAHEAD_SECONDS_PER_EPISODE[passes] * episodes
    return run.model_copy(update={"priority": min(round(seconds), SEED_ROUND_PRIORITY_STRIDE - 1)})


def _imitation_run(rho_c: float, seed: int, budget: str) -> PlannedRun:
    hyper, steps = learner_budget("imitation", budget)
    return robust_protocol_run(
        "imitation",
        rho_c,
        seed,
        hyper,
        (LEARNER_TAG, SAFE_ARM_TAG, IMITATION_TAG),
        total_steps=steps,
        grid_tag=HEADROOM_TAG,
        budget=budget,
        **safe_arm_settings(),
    )


def headroom_runs(budget: str = "paper", seeds: int = DEFAULT_GRID_SEEDS) -> list[PlannedRun]:
    """At every ``HEADROOM_RHO_C``: the calibrated baselines, the oracle (plant lookahead,
    ``oracle_passes()``), the nominal lookahead (one pass), and the imitation learner (plant
    teacher, safe arm) x seeds, seed-major."""
    check_budget_and_seeds(budget, seeds)
    oracle = {"model": "plant", "passes": oracle_passes()}
    nominal = {"model": "nominal", "passes": 1}
    planned: list[PlannedRun] = []
    for rho_c in HEADROOM_RHO_C:
        planned.extend(calibrated_baselines(rho_c, HEADROOM_TAG, budget))
        planned.append(_lookahead_run(rho_c, oracle, ORACLE_TAG, budget))
        planned.append(_lookahead_run(rho_c, nominal, DEPLOYABLE_LOOKAHEAD_TAG, budget))
    for seed in range(seeds):
        planned += [_imitation_run(rho_c, seed, budget) for rho_c in HEADROOM_RHO_C]
    return planned


def _describe_headroom(request: GridRequest) -> dict[str, Any]:
    imitation = RunConfig(algorithm="imitation", rho_c=HEADROOM_RHO_C[0], **safe_arm_settings())
    return {
        "kind": "headroom",
        "budget": request.budget,
        "seeds": request.seeds,
        "rho_c": list(HEADROOM_RHO_C),
        "oracle": {
            "model": "plant",
            "passes": oracle_passes(),
            "budget_seconds": ORACLE_BUDGET_SECONDS,
            "seconds_per_episode_by_passes": {
                str(k): v for k, v in LOOKAHEAD_SECONDS_PER_EPISODE.items()
            },
        },
        "deployable_lookahead": {"model": "nominal", "passes": 1},
        "imitation": {
            "hyperparameters": imitation.typed_hyperparameters().model_dump(mode="json"),
            "total_steps": ALGORITHMS["imitation"].default_total_steps,
            "safe_arm": {
                key: value.model_dump(mode="json") for key, value in safe_arm_settings().items()
            },
        },
    }


GRID = Grid(
    "headroom",
    "headroom grid",
    "the oracle (plant lookahead, a bound), the deployable nominal lookahead and the imitation "
    "learner (plant teacher, safe arm) beside the calibrated baselines at rho_c {"
    + ", ".join(f"{r:g}" for r in HEADROOM_RHO_C)
    + "} (beyond the paper)",
    lambda request: headroom_runs(request.budget, request.seeds),
    _describe_headroom,
)

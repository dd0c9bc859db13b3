"""What every grid plans with: the calibrated baselines, the learners seed-major and longest
first, the budgets, the robust protocol's start sets, each planned run's queue priority, and
``Grid``, the entry of a grid in the registry (``worker.config.grids``).

Every planned run carries a ``priority`` (``planned_priority``): workers claim the queued run of
highest priority first. Seeds come in rounds (every run of seed 0, then of seed 1, ...), so a grid
stopped part-way has every learner cell at the same number of seeds; within a round the longest
run is claimed first (its expected wall time in whole seconds, ``expected_seconds``, from each
algorithm's measured ``paper_budget_seconds``), so each round ends with its short runs spread over
the workers rather than one long run keeping a worker busy alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import Field

from worker.config import EvaluationConfig, RunConfig, StrictModel
from worker.config.algorithms import ALGORITHMS, BUILTIN_ALGORITHMS
from worker.config.methods import method_label, run_name

# --- the learners and calibrated baselines of the Table I, robust and trade-off grids --------

TABLE_ONE_LEARNERS: tuple[str, ...] = ("lstdq", "sac", "ddqn", "ddqn_lstm_per", "ppo", "ppo_lstm")
# The threshold baseline is calibrated, not hand-picked: every value is run and the report
# takes the best per rho_c (tag "threshold-calibration").
TABLE_ONE_THRESHOLDS: dict[str, tuple[float, ...]] = {
    "tracking_error": (0.0025, 0.01, 0.04, 0.16, 0.64),
    "state_deviation": (0.05, 0.1, 0.2, 0.4),
}
# The guarded threshold (variant tracking_error_or_steps): squared tracking error thresholds x
# the most steps between solves, calibrated on validation starts like the other baselines.
TABLE_ONE_GUARDED_THRESHOLDS: tuple[float, ...] = (0.0025, 0.01, 0.04)
TABLE_ONE_GUARDED_MAX_STEPS: tuple[int, ...] = (3, 4, 5, 6)
# Every period from 1 (= always) to 8: the best fixed schedule is chosen on validation starts.
TABLE_ONE_PERIODS: tuple[int, ...] = tuple(range(1, 9))
# The robust protocol of every Table I grid run: x0 (Table I as the paper evaluates it) plus
# validation starts (checkpoint selection, baseline calibration) and test starts (scored).
GRID_VALIDATION_STARTS = 20
GRID_TEST_STARTS = 50
GRID_EVALUATION = EvaluationConfig(
    validation_starts=GRID_VALIDATION_STARTS, test_starts=GRID_TEST_STARTS
)
# The short budget's protocol: the same three sets, fewer starts (a smoke run checks that every
# part works, not what it measures; its baselines then take about 1 s instead of 7 s).
SHORT_GRID_VALIDATION_STARTS = 4
SHORT_GRID_TEST_STARTS = 8
SHORT_GRID_EVALUATION = EvaluationConfig(
    validation_starts=SHORT_GRID_VALIDATION_STARTS, test_starts=SHORT_GRID_TEST_STARTS
)
DEFAULT_GRID_SEEDS = 5
TABLE_ONE_TAG = "table-i"  # tag of every run of the Table I grid
LEARNER_TAG = "learner"  # tag of every learner run a grid plans
# "short" is a smoke version of the grid (CI runs it): a few training episodes per learner,
# evaluated on ``SHORT_GRID_EVALUATION``.
SHORT_BUDGET_STEPS = 300
SHORT_BUDGET_HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "ppo": {"n_steps": 100, "batch_size": 50},
    "ppo_lstm": {"n_steps": 100, "batch_size": 50},
    "lstdq": {"batch_episodes": 1},
}


# --- expected durations: the claim order of planned runs --------------------------------------

# The measured wall time of one run at each built-in learner's paper budget, in seconds
# (``AlgorithmSpec.paper_budget_seconds``, declared with the algorithm in worker.config.algorithms).
PAPER_BUDGET_SECONDS: dict[str, float] = {
    name: spec.paper_budget_seconds
    for name, spec in BUILTIN_ALGORITHMS.items()
    if spec.paper_budget_seconds is not None
}
# The Table I learners by that measured wall time, longest first (the creation order of a grid's
# learner runs within a seed; the claim order is ``planned_priority``).
TABLE_ONE_LEARNERS_LONGEST_FIRST: tuple[str, ...] = tuple(
    sorted(TABLE_ONE_LEARNERS, key=lambda name: -PAPER_BUDGET_SECONDS[name])
)
# Seconds of a run that does not train (every baseline, whatever its budget): the evaluation
# episodes alone (measured: 1 to 11 s, median 3 s; 5 s is the planning figure).
BASELINE_SECONDS = 5.0


def expected_seconds(config: RunConfig) -> float:
    """The expected wall time of a run on the development machine, in seconds.

    Baselines: ``BASELINE_SECONDS``. Learners: the evaluation time of a baseline plus the
    measured training time scaled by ``total_steps`` against the paper budget (the short
    budget's 300 steps: 6 to 7 s). A learner without a measurement counts as the longest
    measured one (better claimed too early than too late).
    """
    spec = ALGORITHMS[config.algorithm]
    if not spec.learned:
        return BASELINE_SECONDS
    measured = spec.paper_budget_seconds
    paper = max(PAPER_BUDGET_SECONDS.values()) if measured is None else measured
    share = config.total_steps / spec.default_total_steps
    return BASELINE_SECONDS + (paper - BASELINE_SECONDS) * share


def expected_priority(config: RunConfig) -> int:
    """A planned run's queue priority: its expected seconds, rounded (longest claimed first)."""
    return round(expected_seconds(config))


# Priority between two seed rounds: more than any run's expected seconds, so that every run of
# seed n is claimed before any of seed n + 1 (a run expected to take longer counts as this long).
SEED_ROUND_PRIORITY_STRIDE = 10_000
# Seeds from this one on share the last round, so every priority stays within the queue's
# bounds (db.queue.check_priority: -1,000,000 .. 1,000,000) whatever seed a sweep is given.
LAST_SEED_ROUND = 99


def planned_priority(config: RunConfig) -> int:
    """A planned run's queue priority: its seed's round first, then longest first.

    ``expected_priority`` (capped below the stride) minus ``round * SEED_ROUND_PRIORITY_STRIDE``,
    the round being the seed (seeds past ``LAST_SEED_ROUND`` share the last one): seed 0 runs
    span 5..9,999, seed 1 runs -9,995..-1, and so on, never below -990,000. A run submitted by
    hand (priority 0) goes after the first seed round of a grid and before the rest.
    """
    duration = min(expected_priority(config), SEED_ROUND_PRIORITY_STRIDE - 1)
    return duration - min(config.seed, LAST_SEED_ROUND) * SEED_ROUND_PRIORITY_STRIDE


def _planned_priority_of(data: dict[str, Any]) -> int:
    config = data.get("config")
    return planned_priority(config) if isinstance(config, RunConfig) else 0


class PlannedRun(StrictModel):
    """One cell of a planned sweep: a unique name within the sweep, its config and tags, and its
    queue priority (default: ``planned_priority`` of the config; higher is claimed first)."""

    name: str
    config: RunConfig
    tags: tuple[str, ...] = ()
    priority: int = Field(default_factory=_planned_priority_of)


BUDGETS: tuple[str, ...] = ("paper", "short")
MAX_GRID_SEEDS = 100


def baselines_and_learners(
    rhos: tuple[float, ...],
    budget: str,
    seeds: int,
    grid_tag: str,
    tags: tuple[str, ...],
    **settings: Any,
) -> list[PlannedRun]:
    """A learner grid's runs, under the robust protocol: the calibrated baselines at each of
    ``rhos``, then every learner x ``rhos`` x seeds (with ``tags`` and ``settings``),
    seed-major and longest first within a seed (the creation order; the claim order is
    ``planned_priority``). Checks ``budget`` and ``seeds`` first."""
    check_budget_and_seeds(budget, seeds)
    planned = [run for rho_c in rhos for run in calibrated_baselines(rho_c, grid_tag, budget)]
    for seed in range(seeds):
        for algorithm in TABLE_ONE_LEARNERS_LONGEST_FIRST:
            hyper, steps = learner_budget(algorithm, budget)
            for rho_c in rhos:
                planned.append(
                    robust_protocol_run(
                        algorithm,
                        rho_c,
                        seed,
                        hyper,
                        tags,
                        total_steps=steps,
                        grid_tag=grid_tag,
                        budget=budget,
                        **settings,
                    )
                )
    return planned


def describe_learner_grid(
    kind: str, request: GridRequest, rhos: tuple[float, ...], **extra: Any
) -> dict[str, Any]:
    """What a learner grid plans (``baselines_and_learners``), as its ``describe`` shows it;
    ``extra``: the grid's own keys, after the common ones."""
    return {
        "kind": kind,
        "budget": request.budget,
        "seeds": request.seeds,
        "algorithms": ["always", "periodic", "threshold", *TABLE_ONE_LEARNERS],
        "rho_c": list(rhos),
        **extra,
    }


def check_budget_and_seeds(budget: str, seeds: int) -> None:
    if budget not in BUDGETS:
        raise ValueError(f"budget: must be one of {', '.join(BUDGETS)}")
    if not 1 <= seeds <= MAX_GRID_SEEDS:
        raise ValueError(f"seeds: must be between 1 and {MAX_GRID_SEEDS}")


GRID_EVAL_EVERY_EPISODES = 25  # periodic evaluations of grid runs (every 2,500 steps)


def grid_evaluation(budget: str) -> EvaluationConfig:
    """The robust protocol's start sets under a budget (``GRID_EVALUATION``; the short budget's
    smoke runs ``SHORT_GRID_EVALUATION``)."""
    return SHORT_GRID_EVALUATION if budget == "short" else GRID_EVALUATION


def learner_budget(algorithm: str, budget: str) -> tuple[dict[str, Any], int]:
    """(hyperparameter overrides, total steps) of a learner under a grid budget."""
    if budget == "short":
        return SHORT_BUDGET_HYPERPARAMETERS.get(algorithm, {}), SHORT_BUDGET_STEPS
    return {}, ALGORITHMS[algorithm].default_total_steps


def grid_config(
    algorithm: str,
    rho_c: float,
    seed: int,
    hyperparameters: dict[str, Any],
    total_steps: int,
    **settings: Any,
) -> RunConfig:
    return RunConfig(
        algorithm=algorithm,
        rho_c=rho_c,
        seed=seed,
        total_steps=total_steps,
        hyperparameters=hyperparameters,
        eval_every_episodes=GRID_EVAL_EVERY_EPISODES,
        **settings,
    )


def robust_protocol_run(
    algorithm: str,
    rho_c: float,
    seed: int,
    hyperparameters: dict[str, Any],
    tags: tuple[str, ...],
    total_steps: int = 100,
    grid_tag: str = TABLE_ONE_TAG,
    budget: str = "paper",
    **settings: Any,
) -> PlannedRun:
    """A run under the robust protocol (x0 + validation + test starts), tagged with its grid."""
    evaluation = grid_evaluation(budget)
    config = grid_config(
        algorithm, rho_c, seed, hyperparameters, total_steps, evaluation=evaluation, **settings
    )
    return PlannedRun(name=run_name(config), config=config, tags=(grid_tag, *tags))


def calibrated_baselines(rho_c: float, grid_tag: str, budget: str) -> list[PlannedRun]:
    """always, every period, every threshold setting and every guarded threshold at ``rho_c``.

    Deterministic, so one seed each; the report picks each baseline's setting on validation
    starts (tag ``threshold-calibration`` for the thresholds).
    """
    calibration = ("baseline", "threshold-calibration")
    planned = [
        robust_protocol_run("always", rho_c, 0, {}, ("baseline",), grid_tag=grid_tag, budget=budget)
    ]
    for period in TABLE_ONE_PERIODS:
        planned.append(
            robust_protocol_run(
                "periodic",
                rho_c,
                0,
                {"period_steps": period},
                ("baseline",),
                grid_tag=grid_tag,
                budget=budget,
            )
        )
    settings: list[dict[str, Any]] = [
        {"variant": variant, "threshold": threshold}
        for variant, thresholds in TABLE_ONE_THRESHOLDS.items()
        for threshold in thresholds
    ]
    settings += [
        {"variant": "tracking_error_or_steps", "threshold": threshold, "max_steps": max_steps}
        for threshold in TABLE_ONE_GUARDED_THRESHOLDS
        for max_steps in TABLE_ONE_GUARDED_MAX_STEPS
    ]
    for hyper in settings:
        planned.append(
            robust_protocol_run(
                "threshold", rho_c, 0, hyper, calibration, grid_tag=grid_tag, budget=budget
            )
        )
    return planned


# --- a grid in the registry ------------------------------------------------------------------

# The two best learners of the paper's Table I: the default learners of a grid that takes a choice
# (the extended grid's rho_c sweep).
EXTENDED_DEFAULT_LEARNERS: tuple[str, ...] = ("ddqn_lstm_per", "ppo_lstm")


@dataclass(frozen=True)
class GridRequest:
    """What a grid is planned from: the budget, the seeds, and where a grid takes them, the
    learners (``Grid.uses_learners``) or one configuration (``Grid.needs_config``)."""

    budget: str = "paper"
    seeds: int = DEFAULT_GRID_SEEDS
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS
    config: RunConfig | None = None


@dataclass(frozen=True)
class Grid:
    """A named grid: its planner, the name of its sweep and the description stored with it.

    ``uses_learners``: the planner takes a learner choice (``--learners``), which is then part
    of the sweep's name. ``needs_config``: the grid is of one configuration (``--config``), whose
    method label is part of the sweep's name; such a grid is planned by ``empc reproduce`` only
    (the dashboard sweeps any configuration over rho_c with ``POST /api/sweeps``). The seed
    count is never part of the name: more seeds grow the same sweep.
    """

    name: str
    title: str
    summary: str
    plan: Callable[[GridRequest], list[PlannedRun]]
    describe: Callable[[GridRequest], dict[str, Any]]
    uses_learners: bool = False
    needs_config: bool = False

    def sweep_name(self, request: GridRequest) -> str:
        """The sweep's name, shared by ``empc reproduce`` and ``POST /api/reproduce`` (the key a
        grid resumes by); learners given in another order do not make another sweep."""
        chosen = ""
        if self.uses_learners and set(request.learners) != set(EXTENDED_DEFAULT_LEARNERS):
            chosen = f", learners {','.join(sorted(request.learners))}"
        of = ""
        if self.needs_config and request.config is not None:
            of = f" of {method_label(request.config.algorithm, request.config.model_dump(mode='json'))}"
        return f"Reproduce {self.title}{of} ({request.budget} budget{chosen})"

    def checked(self, request: GridRequest) -> GridRequest:
        """``request`` if this grid can be planned from it; a ValueError naming the field."""
        if self.needs_config and request.config is None:
            raise ValueError(f"config: the {self.name} grid is of one configuration; give it")
        if not self.needs_config and request.config is not None:
            raise ValueError(f"config: the {self.name} grid takes no configuration")
        return request

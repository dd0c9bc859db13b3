"""Grid planners: the named grids ``empc reproduce --grid`` and ``POST /api/reproduce`` queue.

A grid is a list of ``PlannedRun`` (a name unique within the grid, a ``RunConfig``, tags). Names
are stable (``worker.config.methods.run_name``), so planning the same grid again finds the runs
that exist and the sweep resumes (``db.sweeps.ensure_sweep``). ``GRIDS`` is the registry: each
``Grid`` has its planner, its sweep name and the description stored with the sweep. To add a
grid, write its planner and register it (``docs/contributing.md``).

- ``table1``: the paper's Table I (learners x rho_c x seeds, calibrated baselines), every run
  also evaluated on validation and test starts;
- ``extended``: a rho_c sweep with the fixed schedules and a steps-since-event ablation;
- ``robust``: the safe learned-trigger arm (features observation, normalisation, guard,
  randomised training starts) against calibrated baselines under the robust protocol.

Every planned run carries a ``priority`` (``planned_priority``): workers claim the queued run of
highest priority first. Seeds come in rounds (every run of seed 0, then of seed 1, ...), so a grid
stopped part-way has every learner cell at the same number of seeds; within a round the longest
run is claimed first (its expected wall time in whole seconds, ``expected_seconds``, from the
measured ``PAPER_BUDGET_SECONDS``), so each round ends with its short runs spread over the workers
rather than one long run keeping a worker busy alone.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import Field

from worker.config import (
    EvaluationConfig,
    GuardConfig,
    ObservationConfig,
    RunConfig,
    ScenarioConfig,
    StrictModel,
)
from worker.config.methods import method_label, run_name
from worker.hyperparams import ALGORITHMS, BUILTIN_ALGORITHMS

# --- the paper's Table I grid ----------------------------------------------------------------

TABLE_ONE_RHO_C: tuple[float, ...] = (0.0, 0.001, 0.01)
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
# (``AlgorithmSpec.paper_budget_seconds``, declared with the algorithm in worker.hyperparams).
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


def table_one_runs(budget: str = "paper", seeds: int = DEFAULT_GRID_SEEDS) -> list[PlannedRun]:
    """The runs that reproduce Table I: learners x rho_c x seeds, calibrated baselines.

    ``budget="paper"`` uses each algorithm's paper budget (50,000 steps off-policy, 100,000 on
    PPO); ``"short"`` a smoke budget. Deterministic baselines get one seed. Every run is
    evaluated on x0 (the paper's protocol), 20 validation and 50 test starts (the robust
    protocol), so one grid feeds both sections of the report. Names are stable, so re-planning
    the same grid finds the runs that already exist.
    """
    _check_budget_and_seeds(budget, seeds)
    planned: list[PlannedRun] = []
    for rho_c in TABLE_ONE_RHO_C:
        planned.extend(_calibrated_baselines(rho_c, TABLE_ONE_TAG, budget))
    # Seed-major, longest learners first within a seed: the order of creation, and the claim
    # order too (``planned_priority``: seed rounds, longest first within a round), so a grid
    # stopped part-way has every cell at the same number of seeds.
    planned += _seed_major_learners(TABLE_ONE_RHO_C, budget, seeds, TABLE_ONE_TAG, (LEARNER_TAG,))
    return planned


def _seed_major_learners(
    rhos: tuple[float, ...],
    budget: str,
    seeds: int,
    grid_tag: str,
    tags: tuple[str, ...],
    **settings: Any,
) -> list[PlannedRun]:
    """Every learner x ``rhos`` x seeds under the robust protocol, seed-major and longest first
    within a seed (the creation order; the claim order is ``planned_priority``)."""
    planned = []
    for seed in range(seeds):
        for algorithm in TABLE_ONE_LEARNERS_LONGEST_FIRST:
            hyper, steps = _learner_budget(algorithm, budget)
            for rho_c in rhos:
                planned.append(
                    _planned(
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


BUDGETS: tuple[str, ...] = ("paper", "short")
MAX_GRID_SEEDS = 100


def _check_budget_and_seeds(budget: str, seeds: int) -> None:
    if budget not in BUDGETS:
        raise ValueError(f"budget: must be one of {', '.join(BUDGETS)}")
    if not 1 <= seeds <= MAX_GRID_SEEDS:
        raise ValueError(f"seeds: must be between 1 and {MAX_GRID_SEEDS}")


GRID_EVAL_EVERY_EPISODES = 25  # periodic evaluations of grid runs (every 2,500 steps)


def grid_evaluation(budget: str) -> EvaluationConfig:
    """The robust protocol's start sets under a budget (``GRID_EVALUATION``; the short budget's
    smoke runs ``SHORT_GRID_EVALUATION``)."""
    return SHORT_GRID_EVALUATION if budget == "short" else GRID_EVALUATION


def _learner_budget(algorithm: str, budget: str) -> tuple[dict[str, Any], int]:
    """(hyperparameter overrides, total steps) of a learner under a grid budget."""
    if budget == "short":
        return SHORT_BUDGET_HYPERPARAMETERS.get(algorithm, {}), SHORT_BUDGET_STEPS
    return {}, ALGORITHMS[algorithm].default_total_steps


def _grid_config(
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


def _planned(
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
    config = _grid_config(
        algorithm, rho_c, seed, hyperparameters, total_steps, evaluation=evaluation, **settings
    )
    return PlannedRun(name=run_name(config), config=config, tags=(grid_tag, *tags))


def _calibrated_baselines(rho_c: float, grid_tag: str, budget: str) -> list[PlannedRun]:
    """always, every period, every threshold setting and every guarded threshold at ``rho_c``.

    Deterministic, so one seed each; the report picks each baseline's setting on validation
    starts (tag ``threshold-calibration`` for the thresholds).
    """
    calibration = ("baseline", "threshold-calibration")
    planned = [_planned("always", rho_c, 0, {}, ("baseline",), grid_tag=grid_tag, budget=budget)]
    for period in TABLE_ONE_PERIODS:
        planned.append(
            _planned(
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
            _planned("threshold", rho_c, 0, hyper, calibration, grid_tag=grid_tag, budget=budget)
        )
    return planned


# --- beyond the paper: the extended grid -----------------------------------------------------

# Half-decade steps from 1e-4 to 1e-1: the grid contains Table I's non-zero rho_c values (0.001,
# 0.01), so the sweep's cells line up with Table I's cell for cell.
EXTENDED_LOG_RHO_C_COUNT = 7
EXTENDED_LOG_RHO_C_RANGE: tuple[float, float] = (1e-4, 1e-1)
# 0 plus log-spaced values, rounded to 3 significant digits so the run names stay short and stable.
EXTENDED_RHO_C: tuple[float, ...] = (
    0.0,
    *(
        float(f"{1e-4 * 1e3 ** (i / (EXTENDED_LOG_RHO_C_COUNT - 1)):.3g}")
        for i in range(EXTENDED_LOG_RHO_C_COUNT)
    ),
)
# The two best learners of the paper's Table I: the default learners of the rho_c sweep.
EXTENDED_DEFAULT_LEARNERS: tuple[str, ...] = ("ddqn_lstm_per", "ppo_lstm")
EXTENDED_PERIODS: tuple[int, ...] = (2, 3, 5)  # the fixed schedules beside the rho_c sweep
# Learners without memory: the ones for which observing steps-since-last-event can matter.
ABLATION_LEARNERS: tuple[str, ...] = ("lstdq", "sac", "ddqn", "ppo")
EXTENDED_EVAL_RANDOM_EPISODES = 20


def extended_runs(
    budget: str = "paper", seeds: int = 3, learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS
) -> list[PlannedRun]:
    """The grid beyond Table I, every run evaluated on 1 deterministic + 20 randomised episodes.

    (a) rho_c sweep: ``EXTENDED_RHO_C`` for ``learners`` x seeds, with the always and periodic
    baselines at the same values (the A_f vs E_mpc Pareto front); (b) the steps-since-event
    ablation: the non-recurrent learners at the Table I rho_c values, with and without the
    observation (the "without" control is evaluated like the ablation, so the pair compares
    like with like), and always-triggering at those values (the MPC time reference). A cell in
    both parts is planned once.
    """
    _check_budget_and_seeds(budget, seeds)
    if not learners:
        raise ValueError("learners: give at least one learned algorithm")
    for algorithm in learners:
        if algorithm not in ALGORITHMS or not ALGORITHMS[algorithm].learned:
            raise ValueError(f"learners: {algorithm!r} is not a learned algorithm")
    if len(set(learners)) != len(learners):
        raise ValueError("learners: each algorithm once")
    planned: dict[str, PlannedRun] = {}

    def add(run: PlannedRun) -> None:
        previous = planned.setdefault(run.name, run)
        if previous is run:
            return
        if previous.config != run.config:  # a name is the identity of a cell; never reuse it
            raise ValueError(f"two different runs planned under the name {run.name!r}")
        # A cell serving both parts carries both parts' tags.
        merged = (*previous.tags, *(tag for tag in run.tags if tag not in previous.tags))
        planned[run.name] = previous.model_copy(update={"tags": merged})

    for rho_c in EXTENDED_RHO_C:
        add(_extended("always", rho_c, 0, {}, ("baseline", "rho-sweep")))
        for period in EXTENDED_PERIODS:
            add(
                _extended("periodic", rho_c, 0, {"period_steps": period}, ("baseline", "rho-sweep"))
            )
        for algorithm in learners:
            for seed in range(seeds):
                add(_extended_learner(algorithm, rho_c, seed, budget, False, ("rho-sweep",)))
    for rho_c in TABLE_ONE_RHO_C:
        # always at the ablation's rho_c values too: the reference of the MPC time saved.
        add(_extended("always", rho_c, 0, {}, ("baseline", "ablation")))
        for algorithm in ABLATION_LEARNERS:
            for seed in range(seeds):
                for observe in (False, True):
                    add(_extended_learner(algorithm, rho_c, seed, budget, observe, ("ablation",)))
    return list(planned.values())


def _extended_learner(
    algorithm: str, rho_c: float, seed: int, budget: str, observe: bool, tags: tuple[str, ...]
) -> PlannedRun:
    hyper, steps = _learner_budget(algorithm, budget)
    return _extended(algorithm, rho_c, seed, hyper, (LEARNER_TAG, *tags), steps, observe=observe)


def _extended(
    algorithm: str,
    rho_c: float,
    seed: int,
    hyperparameters: dict[str, Any],
    tags: tuple[str, ...],
    total_steps: int = 100,
    observe: bool = False,
) -> PlannedRun:
    config = _grid_config(
        algorithm,
        rho_c,
        seed,
        hyperparameters,
        total_steps,
        eval_random_episodes=EXTENDED_EVAL_RANDOM_EPISODES,
        observation=ObservationConfig(steps_since_event=observe),
    )
    return PlannedRun(name=run_name(config), config=config, tags=("extended", *tags))


# --- beyond the paper: the robust grid (safe learned triggering) -----------------------------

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
    _check_budget_and_seeds(budget, seeds)
    planned: list[PlannedRun] = []
    for rho_c in ROBUST_RHO_C:
        planned.extend(_calibrated_baselines(rho_c, ROBUST_TAG, budget))
    planned += _seed_major_learners(
        ROBUST_RHO_C, budget, seeds, ROBUST_TAG, (LEARNER_TAG, SAFE_ARM_TAG), **safe_arm_settings()
    )
    return planned


# --- beyond the paper: the trade-off sweep of one configuration -----------------------------

TRADEOFF_TAG = "tradeoff"  # tag of every run of a trade-off grid
# The rho_c values of the curve at and above 0.001 (the extended grid's half-decade steps) that
# the robust grid does not already train: together with its two they make the curve.
TRADEOFF_RHO_C: tuple[float, ...] = tuple(
    r for r in EXTENDED_RHO_C if r >= min(ROBUST_RHO_C) and r not in ROBUST_RHO_C
)


def tradeoff_runs(
    config: RunConfig, budget: str = "paper", seeds: int = DEFAULT_GRID_SEEDS
) -> list[PlannedRun]:
    """A rho_c sweep of one configuration (e.g. ``docs/results/best_trigger_rho_0.01.json``):
    ``config`` at every ``TRADEOFF_RHO_C`` x seeds, beside the calibrated baselines there.

    The configuration keeps everything but ``rho_c`` and ``seed`` (and, with the short budget,
    its training length and the number of evaluation starts). Its points at the robust grid's
    rho_c are that grid's runs (same names), so the report reads both sweeps for the whole curve.
    """
    _check_budget_and_seeds(budget, seeds)
    if not config.is_learned:
        raise ValueError("config: a trade-off sweep is of a learned configuration")
    if config.reevaluation is not None:
        raise ValueError("config.reevaluation: give a training configuration")
    planned: list[PlannedRun] = []
    for rho_c in TRADEOFF_RHO_C:
        planned.extend(_calibrated_baselines(rho_c, TRADEOFF_TAG, budget))
    hyper, steps = _learner_budget(config.algorithm, budget)
    fields = config.model_dump(mode="json")
    if budget == "short":
        fields["hyperparameters"] = {**fields["hyperparameters"], **hyper}
        fields["total_steps"] = steps
        short = grid_evaluation(budget)
        fields["evaluation"] = {
            **fields["evaluation"],
            "validation_starts": short.validation_starts,
            "test_starts": short.test_starts,
        }
    for seed in range(seeds):
        for rho_c in TRADEOFF_RHO_C:
            run = RunConfig.model_validate({**fields, "rho_c": rho_c, "seed": seed})
            planned.append(
                PlannedRun(name=run_name(run), config=run, tags=(TRADEOFF_TAG, LEARNER_TAG))
            )
    return planned


# --- the registry ------------------------------------------------------------------------------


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


def _describe_table_one(request: GridRequest) -> dict[str, Any]:
    return {
        "kind": "table-i",
        "budget": request.budget,
        "seeds": request.seeds,
        "algorithms": ["always", "periodic", "threshold", *TABLE_ONE_LEARNERS],
        "rho_c": list(TABLE_ONE_RHO_C),
    }


def _describe_extended(request: GridRequest) -> dict[str, Any]:
    return {
        "kind": "extended",
        "budget": request.budget,
        "seeds": request.seeds,
        "algorithms": ["always", "periodic", *request.learners],
        "rho_c": list(EXTENDED_RHO_C),
        "ablation_algorithms": list(ABLATION_LEARNERS),
        "ablation_rho_c": list(TABLE_ONE_RHO_C),
        "eval_random_episodes": EXTENDED_EVAL_RANDOM_EPISODES,
    }


def _describe_robust(request: GridRequest) -> dict[str, Any]:
    return {
        "kind": "robust",
        "budget": request.budget,
        "seeds": request.seeds,
        "algorithms": ["always", "periodic", "threshold", *TABLE_ONE_LEARNERS],
        "rho_c": list(ROBUST_RHO_C),
        "safe_arm": {
            key: value.model_dump(mode="json") for key, value in safe_arm_settings().items()
        },
        "paper_arm": "the table1 grid's learner runs at the same rho_c",
    }


def _describe_tradeoff(request: GridRequest) -> dict[str, Any]:
    assert request.config is not None  # Grid.checked
    return {
        "kind": "tradeoff",
        "budget": request.budget,
        "seeds": request.seeds,
        "rho_c": list(TRADEOFF_RHO_C),
        "config": request.config.model_dump(mode="json"),
        "other_points": "the robust grid's runs of this configuration at "
        + ", ".join(f"{r:g}" for r in ROBUST_RHO_C),
    }


def _plan_tradeoff(request: GridRequest) -> list[PlannedRun]:
    assert request.config is not None  # Grid.checked
    return tradeoff_runs(request.config, request.budget, request.seeds)


GRIDS: dict[str, Grid] = {
    grid.name: grid
    for grid in (
        Grid(
            "table1",
            "Table I",
            "the paper's Table I: learners x rho_c {0, 0.001, 0.01}, calibrated baselines",
            lambda request: table_one_runs(request.budget, request.seeds),
            _describe_table_one,
        ),
        Grid(
            "extended",
            "extended grid",
            "rho_c sweep of --learners with fixed schedules, steps-since-event ablation, "
            "randomised-start evaluation (beyond the paper)",
            lambda request: extended_runs(request.budget, request.seeds, request.learners),
            _describe_extended,
            uses_learners=True,
        ),
        Grid(
            "robust",
            "robust grid",
            "safe learned triggering: every learner with features, normalisation, guard and "
            "randomised training starts at rho_c {0.001, 0.01}, calibrated baselines (beyond "
            "the paper; its paper-observation arm is the table1 grid)",
            lambda request: robust_runs(request.budget, request.seeds),
            _describe_robust,
        ),
        Grid(
            "tradeoff",
            "trade-off grid",
            "one configuration (--config, e.g. docs/results/best_trigger_rho_0.01.json) at "
            "rho_c {" + ", ".join(f"{r:g}" for r in TRADEOFF_RHO_C) + "} with the calibrated "
            "baselines: with the robust grid's points, its A_f vs E_mpc curve",
            _plan_tradeoff,
            _describe_tradeoff,
            needs_config=True,
        ),
    )
}
GRID_NAMES: tuple[str, ...] = tuple(GRIDS)
# The grids POST /api/reproduce plans (a grid of one configuration is planned by the CLI).
API_GRID_NAMES: tuple[str, ...] = tuple(
    name for name, grid in GRIDS.items() if not grid.needs_config
)


def get_grid(name: str) -> Grid:
    if name not in GRIDS:
        raise ValueError(f"grid: must be one of {', '.join(GRID_NAMES)}")
    return GRIDS[name]


@dataclass(frozen=True)
class PlannedSweep:
    """What planning a named grid gives: the sweep's name (its resume key), the description
    stored with it and its runs. ``empc reproduce`` and ``POST /api/reproduce`` both plan
    through ``plan_sweep`` and hand the result to ``db.sweeps.ensure_sweep``."""

    name: str
    description: dict[str, Any]
    runs: list[PlannedRun]


def plan_sweep(
    grid: str,
    budget: str = "paper",
    seeds: int = DEFAULT_GRID_SEEDS,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
    config: RunConfig | None = None,
) -> PlannedSweep:
    """The named grid's sweep: name, description and planned runs."""
    chosen = get_grid(grid)
    request = chosen.checked(GridRequest(budget, seeds, learners, config))
    return PlannedSweep(chosen.sweep_name(request), chosen.describe(request), chosen.plan(request))


RERUN_LABEL_MAX_CHARS = 60


def check_rerun_label(label: str) -> str:
    """A ``--rerun`` label, stripped; ValueError when it is blank, too long or has control
    characters (it becomes part of the sweep's name)."""
    text = label.strip()
    if not text:
        raise ValueError("give a non-empty label")
    if len(text) > RERUN_LABEL_MAX_CHARS:
        raise ValueError(f"at most {RERUN_LABEL_MAX_CHARS} characters")
    if any(not character.isprintable() for character in text):
        raise ValueError("printable characters only")
    return text


def rerun_sweep(planned: PlannedSweep, label: str | None) -> PlannedSweep:
    """The grid planned again from scratch in a sweep of its own (``label``; None: the grid's
    own sweep): the same runs under the same names, the sweep named after the grid's sweep and
    the label, which the description keeps as ``rerun``. Planning it again with the same label
    resumes it, as the grid's own sweep resumes."""
    if label is None:
        return planned
    return PlannedSweep(
        f"{planned.name}, rerun {label}", {**planned.description, "rerun": label}, planned.runs
    )


def grid_runs(
    grid: str,
    budget: str = "paper",
    seeds: int = 3,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
    config: RunConfig | None = None,
) -> list[PlannedRun]:
    """The planned runs of the named grid (``GRIDS``)."""
    return plan_sweep(grid, budget, seeds, learners, config).runs


def reproduce_sweep_name(
    grid: str,
    budget: str,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
    config: RunConfig | None = None,
) -> str:
    """The sweep name of the named grid (``Grid.sweep_name``)."""
    chosen = get_grid(grid)
    return chosen.sweep_name(chosen.checked(GridRequest(budget, 1, learners, config)))


def reproduce_grid_description(
    grid: str,
    budget: str,
    seeds: int,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
    config: RunConfig | None = None,
) -> dict[str, Any]:
    """The sweep's stored ``grid`` JSON: what was planned, for people reading the sweep."""
    chosen = get_grid(grid)
    return chosen.describe(chosen.checked(GridRequest(budget, seeds, learners, config)))

"""``extended``: a rho_c sweep with the fixed schedules and a steps-since-event ablation."""

from __future__ import annotations

from typing import Any

from worker.config import ObservationConfig
from worker.config.algorithms import ALGORITHMS
from worker.config.grids.planning import (
    EXTENDED_DEFAULT_LEARNERS,
    LEARNER_TAG,
    Grid,
    GridRequest,
    PlannedRun,
    check_budget_and_seeds,
    grid_config,
    learner_budget,
)
from worker.config.grids.table_one import TABLE_ONE_RHO_C
from worker.config.methods import run_name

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
    check_budget_and_seeds(budget, seeds)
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
    hyper, steps = learner_budget(algorithm, budget)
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
    config = grid_config(
        algorithm,
        rho_c,
        seed,
        hyperparameters,
        total_steps,
        eval_random_episodes=EXTENDED_EVAL_RANDOM_EPISODES,
        observation=ObservationConfig(steps_since_event=observe),
    )
    return PlannedRun(name=run_name(config), config=config, tags=("extended", *tags))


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


GRID = Grid(
    "extended",
    "extended grid",
    "rho_c sweep of --learners with fixed schedules, steps-since-event ablation, "
    "randomised-start evaluation (beyond the paper)",
    lambda request: extended_runs(request.budget, request.seeds, request.learners),
    _describe_extended,
    uses_learners=True,
)

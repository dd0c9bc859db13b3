"""``RunConfig``: everything that defines one run, validated, with no heavy imports.

The REST API validates submitted runs with it, the database stores ``model_dump(mode="json")``
and the worker rebuilds it with ``RunConfig.model_validate``. Units are in the field names.
Defaults reproduce the paper's Table I setup (``docs/paper.md``).
"""

from __future__ import annotations

import json
import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from worker.hyperparams import (
    ALGORITHM_NAMES,
    ALGORITHMS,
    STOCHASTIC_POLICY_ALGORITHMS,
    validate_hyperparameters,
)

PAPER_INITIAL_STATE: tuple[float, float, float, float, float, float] = (
    0.0,  # l_x, m
    10.0,  # v_x, m/s
    0.0,  # l_y, m
    -0.0691,  # v_y, m/s
    0.2343,  # psi, rad
    -0.0123,  # r, rad/s
)

MAX_ABS_VALUE = 1e9  # anything larger is a typo or an attack, never a physical setting
# Seeds of randomised-start evaluation episodes: config.seed + this + i, apart from training seeds.
RANDOM_EVALUATION_SEED_OFFSET = 1_000_003


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


def _check_finite_tree(value: Any, path: str) -> None:
    """Reject NaN, inf and absurd magnitudes anywhere inside nested lists and dicts."""
    if isinstance(value, bool):
        return
    if isinstance(value, int | float):
        if not math.isfinite(value):
            raise ValueError(f"{path}: must be a finite number")
        if abs(value) > MAX_ABS_VALUE:
            raise ValueError(f"{path}: magnitude above {MAX_ABS_VALUE:g}")
    elif isinstance(value, dict):
        for key, item in value.items():
            _check_finite_tree(item, f"{path}.{key}")
    elif isinstance(value, list | tuple):
        for index, item in enumerate(value):
            _check_finite_tree(item, f"{path}[{index}]")


class ScenarioConfig(StrictModel):
    """The path-following task: reference path, timing, initial state, termination."""

    path_amplitude_m: float = Field(
        4.0, gt=0.0, le=100.0, description="Amplitude of the sine path."
    )
    path_period_m: float = Field(
        50.0,
        gt=0.0,
        le=10_000.0,
        description="Spatial period P of the path; 50 m reproduces Table I, the paper's text says 100 m.",
    )
    dt_s: float = Field(0.2, gt=0.0, le=10.0, description="Sampling time of the controller.")
    episode_duration_s: float = Field(20.0, gt=0.0, le=3600.0, description="Episode length T.")
    initial_state: tuple[float, float, float, float, float, float] = Field(
        PAPER_INITIAL_STATE, description="x0 = [l_x, v_x, l_y, v_y, psi, r] (SI units)."
    )
    initial_state_noise: tuple[float, float, float, float, float, float] = Field(
        (0.0, 0.5, 0.5, 0.05, 0.05, 0.02),
        description="Std of the Gaussian perturbation of x0 for randomised-start episodes.",
    )
    divergence_threshold_m2: float = Field(
        100.0, gt=0.0, le=1e6, description="Squared tracking error that terminates an episode."
    )
    divergence_penalty: float = Field(10.0, ge=0.0, le=1e6, description="Extra cost on divergence.")
    stale_prediction: Literal["freeze", "model"] = Field(
        "freeze",
        description="x_bar once the plan is used up: freeze = the plan's last predicted state "
        "(the authors' code), so x_hat - x_bar grows with staleness; model = roll the MPC model "
        "forward under the held input.",
    )

    @property
    def steps_per_episode(self) -> int:
        return round(self.episode_duration_s / self.dt_s)

    train_initial_state_noise: tuple[float, float, float, float, float, float] | None = Field(
        None,
        description="Std of the Gaussian perturbation of x0 at every training episode start, "
        "drawn from the training env's seeded generator; null: training episodes start from "
        "x0 (the paper). Evaluation starts never change.",
    )

    @field_validator("initial_state_noise", "train_initial_state_noise")
    @classmethod
    def _noise_non_negative(cls, value: tuple[float, ...] | None) -> tuple[float, ...] | None:
        if value is not None and any(v < 0 for v in value):
            raise ValueError("standard deviations must be >= 0")
        return value


class MPCConfig(StrictModel):
    """The nonlinear MPC: horizon, discretisation, weights, bounds, solver."""

    horizon: int = Field(5, ge=1, le=50, description="Prediction horizon p (steps).")
    rk4_substeps: int = Field(4, ge=1, le=100, description="RK4 sub-steps per dt in the MPC model.")
    q_tracking: float = Field(2.0, ge=0.0, le=1e6, description="Weight Q_t on the lateral error.")
    q_torque: float = Field(1e-6, ge=0.0, le=1e6, description="Weight on T_f^2.")
    q_steering: float = Field(1e-3, ge=0.0, le=1e6, description="Weight on beta_f^2.")
    torque_bound_nm: float = Field(50.0, gt=0.0, le=1e5, description="|T_f| <= bound (N*m).")
    steering_bound_rad: float = Field(
        0.54105, gt=0.0, le=1.57, description="|beta_f| <= bound (rad)."
    )
    torque_rate_bound_nm: float | None = Field(
        None,
        gt=0.0,
        le=1e5,
        description="|T_f[k] - T_f[k-1]| bound per step; None = off (as the code).",
    )
    steering_rate_bound_rad: float | None = Field(
        None, gt=0.0, le=1.57, description="|beta_f[k] - beta_f[k-1]| bound per step; None = off."
    )
    terminal_weight: float = Field(
        0.0, ge=0.0, le=1e6, description="Extra weight on the terminal tracking error (0 = off)."
    )
    max_iterations: int = Field(100, ge=1, le=10_000, description="Solver iteration cap per solve.")
    compile: bool = Field(
        True, description="Compile the solver with the C compiler when available."
    )


ObservationKind = Literal["paper", "features"]


class ObservationConfig(StrictModel):
    """What the trigger policy observes (``docs/simulation.md``, "Observations")."""

    kind: ObservationKind = Field(
        "paper",
        description="paper: (x_hat, x_bar), the paper's 12 numbers; features: 11 path-relative "
        "features scaled to O(1) (path phase, lateral and heading error, velocities, plan "
        "deviation, steps since the event and plan steps left).",
    )
    steps_since_event: bool = Field(
        False,
        description="Append the steps since the last event to the paper observation (beyond "
        "the paper; the features observation always contains them).",
    )
    normalize: bool = Field(
        False,
        description="Learners normalise observations by running mean and std (SB3 VecNormalize "
        "or an equivalent), saved with the checkpoint and frozen at evaluation.",
    )


class GuardConfig(StrictModel):
    """Safe eMPC (beyond the paper): solve whatever the policy asks once a bound is reached.

    Applies to every policy, learned or baseline, during training and evaluation. A forced
    solve counts in A_f and is charged rho_c like any other solve. Both bounds off (null) by
    default, as in the paper.
    """

    max_steps_since_event: int | None = Field(
        None,
        ge=1,
        le=10_000,
        description="Force a solve when the plan in force is this many steps old (steps since "
        "the last successful solve >= this); null = no bound.",
    )
    max_tracking_error_m: float | None = Field(
        None,
        gt=0.0,
        le=1e3,
        description="Force a solve when |tracking error| >= this at the decision; null = no bound.",
    )

    @property
    def enabled(self) -> bool:
        return self.max_steps_since_event is not None or self.max_tracking_error_m is not None


ActionSelection = Literal["auto", "greedy", "sample"]
MAX_EVALUATION_STARTS = 1000


class EvaluationConfig(StrictModel):
    """How the final evaluation chooses actions and on which starts it scores the policy.

    Three start sets: the paper's x0 (``RunConfig.eval_episodes`` episodes from
    ``scenario.initial_state``), ``validation_starts`` and ``test_starts`` randomised starts
    (x0 plus Gaussian noise of std ``scenario.initial_state_noise``). The validation and test
    sets are disjoint seeded sets that depend on ``starts_seed`` only, never on the run's seed,
    so every run of a comparison is scored on the same test episodes (paired statistics).
    Checkpoints and baseline settings are chosen on validation starts, never on test starts.
    """

    action_selection: ActionSelection = Field(
        "auto",
        description="auto: sample from stochastic policies (ppo, ppo_lstm, sac) and act greedily "
        "otherwise, as the paper's authors did; greedy: argmax always; sample: sample always "
        "(stochastic policies only). Sampling is seeded from the run's seed.",
    )
    validation_starts: int = Field(
        0,
        ge=0,
        le=MAX_EVALUATION_STARTS,
        description="Randomised validation starts: checkpoint selection during training and the "
        "calibration of baselines look at these only (0 = none, the paper's protocol).",
    )
    test_starts: int = Field(
        0,
        ge=0,
        le=MAX_EVALUATION_STARTS,
        description="Randomised test starts scored by the final evaluation; when > 0 the run's "
        "summary is the mean over them (0 = score the x0 episode, the paper's protocol).",
    )
    starts_seed: int = Field(
        0,
        ge=0,
        le=2**31 - 1,
        description="Seed of the validation and test start sets (shared by every run).",
    )

    def resolved_action_selection(self, algorithm: str) -> Literal["greedy", "sample"]:
        """The selection ``auto`` stands for with ``algorithm`` (greedy or sample)."""
        if self.action_selection == "auto":
            return "sample" if algorithm in STOCHASTIC_POLICY_ALGORITHMS else "greedy"
        return self.action_selection


class ReevaluationSource(StrictModel):
    """Marks a run that trains nothing: it evaluates the stored checkpoints of another run."""

    source_run_id: int = Field(..., ge=1, description="The run whose checkpoints are evaluated.")
    checkpoints: dict[str, str] = Field(
        ...,
        min_length=1,
        description="Checkpoint kind (final, best) -> file path, relative to the data directory "
        "(the worker resolves it before the run starts).",
    )


MAX_RUN_WALL_TIME_S = 30 * 24 * 3600.0  # s, upper bound of a run's time limit (30 days)


class RunConfig(StrictModel):
    """One training-and-evaluation run (or, for baselines, one evaluation)."""

    algorithm: str = Field(..., description="Trigger policy: " + ", ".join(ALGORITHM_NAMES))
    rho_c: float = Field(0.01, ge=0.0, le=1e3, description="Trigger cost in the reward (eq. 13).")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="Seed of everything random in the run.")
    total_steps: int = Field(
        50_000,
        gt=0,
        le=100_000_000,
        description="Training budget in env steps (baselines ignore it).",
    )
    eval_episodes: int = Field(
        1, ge=1, le=1000, description="Deterministic evaluation episodes at the end."
    )
    eval_every_episodes: int = Field(
        10, ge=1, le=100_000, description="Evaluate after every N training episodes."
    )
    eval_random_episodes: int = Field(
        0, ge=0, le=1000, description="Extra randomised-start episodes in the final evaluation."
    )
    max_wall_time_s: float | None = Field(
        None,
        gt=0.0,
        le=MAX_RUN_WALL_TIME_S,
        description="The worker fails the run once it has run this long (s); null: the worker's "
        "default (EMPC_WORKER_RUN_TIME_LIMIT_S, none unless set).",
    )
    reward_scale: float = Field(
        1.0,
        gt=0.0,
        le=1e6,
        description="Multiplies the reward learners see during training; never the reported "
        "returns, costs or training curves.",
    )
    scenario: ScenarioConfig = Field(default_factory=ScenarioConfig)
    mpc: MPCConfig = Field(default_factory=MPCConfig)
    observation: ObservationConfig = Field(default_factory=ObservationConfig)
    guard: GuardConfig = Field(default_factory=GuardConfig)
    evaluation: EvaluationConfig = Field(default_factory=EvaluationConfig)
    reevaluation: ReevaluationSource | None = Field(
        None, description="Set by re-evaluations only: evaluate another run's checkpoints."
    )
    hyperparameters: dict[str, Any] = Field(
        default_factory=dict, description="Algorithm hyperparameters; missing ones take defaults."
    )

    @model_validator(mode="before")
    @classmethod
    def _migrate_stored_configs(cls, data: Any) -> Any:
        """Configs stored before ``observation`` existed: ``scenario.observe_steps_since_event``
        moves to ``observation.steps_since_event`` (a true flag wins over the new field)."""
        if not isinstance(data, dict):
            return data
        scenario = data.get("scenario")
        if not isinstance(scenario, dict) or "observe_steps_since_event" not in scenario:
            return data
        data = dict(data)
        scenario = dict(scenario)
        flag = scenario.pop("observe_steps_since_event")
        data["scenario"] = scenario
        if flag:
            observation = data.get("observation")
            if isinstance(observation, BaseModel):
                observation = observation.model_dump()
            observation = dict(observation) if isinstance(observation, dict) else {}
            observation["steps_since_event"] = flag
            data["observation"] = observation
        return data

    @field_validator("algorithm")
    @classmethod
    def _known_algorithm(cls, value: str) -> str:
        if value not in ALGORITHMS:
            raise ValueError(f"unknown algorithm {value!r}; known: {', '.join(ALGORITHM_NAMES)}")
        return value

    @field_validator("hyperparameters")
    @classmethod
    def _finite_hyperparameters(cls, value: dict[str, Any]) -> dict[str, Any]:
        _check_finite_tree(value, "hyperparameters")
        return value

    @model_validator(mode="after")
    def _resolve_hyperparameters(self) -> RunConfig:
        try:
            resolved = validate_hyperparameters(self.algorithm, self.hyperparameters)
        except ValidationError as error:
            first = error.errors()[0]
            where = ".".join(str(part) for part in first["loc"])
            message = str(first["msg"]).removeprefix("Value error, ")
            if not where:  # a model validator names its field: "<field>: <message>"
                where, _, message = message.partition(": ")
            raise ValueError(f"hyperparameters.{where}: {message}") from None
        # Store the complete set so that a stored run says exactly what it ran with.
        object.__setattr__(self, "hyperparameters", resolved.model_dump(mode="json"))
        return self

    @model_validator(mode="after")
    def _consistent_evaluation(self) -> RunConfig:
        if (
            self.evaluation.action_selection == "sample"
            and self.algorithm not in STOCHASTIC_POLICY_ALGORITHMS
            and self.algorithm in ALGORITHMS
            and ALGORITHMS[self.algorithm].learned
        ):
            raise ValueError(
                "evaluation.action_selection: 'sample' needs a stochastic policy ("
                + ", ".join(STOCHASTIC_POLICY_ALGORITHMS)
                + f"); {self.algorithm} acts greedily on its Q values"
            )
        if self.reevaluation is not None and not ALGORITHMS[self.algorithm].learned:
            raise ValueError("reevaluation: only learned runs have checkpoints to re-evaluate")
        if self.observation.kind == "features" and self.observation.steps_since_event:
            raise ValueError(
                "observation.steps_since_event: the features observation always holds the "
                "steps since the event; the flag extends the paper observation only"
            )
        return self

    @property
    def is_learned(self) -> bool:
        return ALGORITHMS[self.algorithm].learned

    def typed_hyperparameters(self) -> Any:
        """The algorithm's hyperparameter model instance."""
        return validate_hyperparameters(self.algorithm, self.hyperparameters)

    @property
    def action_selection(self) -> Literal["greedy", "sample"]:
        """The resolved evaluation action selection (``auto`` made concrete)."""
        return self.evaluation.resolved_action_selection(self.algorithm)


# --- overrides: `empc run --set`, `empc evaluate --set`, POST /api/runs/{id}/evaluations -----

# Top-level keys a re-evaluation may change: how the stored policy is scored, never what it
# was trained on (scenario, MPC, observation, rho_c, hyperparameters, budget).
EVALUATION_SETTING_KEYS: tuple[str, ...] = ("evaluation", "eval_episodes", "eval_random_episodes")


def parse_override_value(text: str) -> Any:
    """A ``--set`` value: JSON where it parses (numbers, null, lists, objects), else the string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def parse_override(text: str) -> tuple[str, Any]:
    """``"dotted.key=value"`` -> (key, value); raises ``ValueError`` on a malformed item."""
    key, separator, value = text.partition("=")
    key = key.strip()
    if not separator or not key:
        raise ValueError(f"--set {text!r}: expected dotted.key=value")
    return key, parse_override_value(value)


def apply_overrides(config: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A copy of the config JSON ``config`` with dotted-key ``overrides`` set (not validated).

    ``{"evaluation.test_starts": 50}`` sets ``config["evaluation"]["test_starts"]``; missing
    intermediate objects are created. Raises ``ValueError`` naming the key when a part of its
    path is not an object.
    """
    result = json.loads(json.dumps(config))
    for key, value in overrides.items():
        parts = key.split(".")
        if not all(parts):
            raise ValueError(f"{key}: empty part in the dotted key")
        node = result
        for depth, part in enumerate(parts[:-1]):
            child = node.get(part)
            if child is None:
                child = node[part] = {}
            if not isinstance(child, dict):
                raise ValueError(f"{'.'.join(parts[: depth + 1])}: is not an object")
            node = child
        node[parts[-1]] = value
    return result


def validation_error_location(error: ValidationError) -> tuple[str, str]:
    """(dotted field location, message) of the first error of a RunConfig validation."""
    first = error.errors()[0]
    where = ".".join(str(part) for part in first["loc"]) or "config"
    message = str(first["msg"]).removeprefix("Value error, ")
    # A model validator raises "<field>: <message>"; report the field it names.
    head, separator, rest = message.partition(": ")
    if separator and " " not in head and where in ("config", head.split(".")[0]):
        return head, rest
    return where, message


REEVALUATION_TAG = "re-evaluation"  # tag of every re-evaluation run
REEVALUATION_MARKER = "re-eval"  # method-label marker: never averaged with its source run
REEVALUATION_NAME_MAX_CHARS = 200  # db.models.NAME_MAX_CHARS


def reevaluation_run_name(source_run_id: int, overrides: dict[str, Any]) -> str:
    """``evaluation of run 12: evaluation.action_selection="sample", ...`` (cut to fit)."""
    name = f"evaluation of run {source_run_id}"
    if overrides:
        name += ": " + ", ".join(f"{key}={json.dumps(value)}" for key, value in overrides.items())
    if len(name) <= REEVALUATION_NAME_MAX_CHARS:
        return name
    return name[: REEVALUATION_NAME_MAX_CHARS - 1] + "…"


def reevaluation_config(
    source: dict[str, Any],
    overrides: dict[str, Any],
    *,
    source_run_id: int,
    checkpoints: dict[str, str],
) -> RunConfig:
    """The config of a re-evaluation of a stored run (its config JSON ``source``).

    Only evaluation settings may change (``EVALUATION_SETTING_KEYS``); anything the policy was
    trained on is refused with a ``ValueError`` naming the field. Raises pydantic's
    ``ValidationError`` for a bad value.
    """
    for key in overrides:
        top = key.split(".")[0]
        if top not in EVALUATION_SETTING_KEYS:
            raise ValueError(
                f"{key}: the policy was trained with this setting; a re-evaluation may only "
                f"change {', '.join(EVALUATION_SETTING_KEYS)}"
            )
    changed = apply_overrides(source, overrides)
    changed["reevaluation"] = {"source_run_id": source_run_id, "checkpoints": dict(checkpoints)}
    return RunConfig.model_validate(changed)


# --- the paper's Table I grid ----------------------------------------------------------------

TABLE_ONE_RHO_C: tuple[float, ...] = (0.0, 0.001, 0.01)
TABLE_ONE_LEARNERS: tuple[str, ...] = ("lstdq", "sac", "ddqn", "ddqn_lstm_per", "ppo", "ppo_lstm")
# The same learners by their measured wall time per paper-budget run on 2 cores, longest first.
TABLE_ONE_LEARNERS_LONGEST_FIRST: tuple[str, ...] = (
    "ppo_lstm",
    "sac",
    "ddqn_lstm_per",
    "ppo",
    "ddqn",
    "lstdq",
)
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
DEFAULT_GRID_SEEDS = 5
# "short" is a smoke version of the grid (CI runs it): a few training episodes per learner.
SHORT_BUDGET_STEPS = 300
SHORT_BUDGET_HYPERPARAMETERS: dict[str, dict[str, Any]] = {
    "ppo": {"n_steps": 100, "batch_size": 50},
    "ppo_lstm": {"n_steps": 100, "batch_size": 50},
    "lstdq": {"batch_episodes": 1},
}


class PlannedRun(StrictModel):
    """One cell of a planned sweep: a unique name within the sweep, its config and tags."""

    name: str
    config: RunConfig
    tags: tuple[str, ...] = ()


def table_one_runs(budget: str = "paper", seeds: int = DEFAULT_GRID_SEEDS) -> list[PlannedRun]:
    """The runs that reproduce Table I: learners x rho_c x seeds, calibrated baselines.

    ``budget="paper"`` uses each algorithm's paper budget (50,000 steps off-policy, 100,000 on
    PPO); ``"short"`` a smoke budget. Deterministic baselines get one seed. Every run is
    evaluated on x0 (the paper's protocol), 20 validation and 50 test starts (the robust
    protocol), so one grid feeds both sections of the report. Names are stable, so re-planning
    the same grid finds the runs that already exist.
    """
    if budget not in ("paper", "short"):
        raise ValueError("budget: must be 'paper' or 'short'")
    if not 1 <= seeds <= 100:
        raise ValueError("seeds: must be between 1 and 100")
    planned: list[PlannedRun] = []
    for rho_c in TABLE_ONE_RHO_C:
        planned.append(_planned("always", rho_c, 0, {}, ("baseline",)))
        for period in TABLE_ONE_PERIODS:
            planned.append(_planned("periodic", rho_c, 0, {"period_steps": period}, ("baseline",)))
        for variant, thresholds in TABLE_ONE_THRESHOLDS.items():
            for threshold in thresholds:
                planned.append(
                    _planned(
                        "threshold",
                        rho_c,
                        0,
                        {"variant": variant, "threshold": threshold},
                        ("baseline", "threshold-calibration"),
                    )
                )
        for threshold in TABLE_ONE_GUARDED_THRESHOLDS:
            for max_steps in TABLE_ONE_GUARDED_MAX_STEPS:
                planned.append(
                    _planned(
                        "threshold",
                        rho_c,
                        0,
                        {
                            "variant": "tracking_error_or_steps",
                            "threshold": threshold,
                            "max_steps": max_steps,
                        },
                        ("baseline", "threshold-calibration"),
                    )
                )
    # Seed-major, longest learners first within a seed: workers claim in this order, so a grid
    # stopped part-way has every cell at the same number of seeds, and a round ends with the
    # short runs instead of one long run keeping a worker busy alone.
    for seed in range(seeds):
        for algorithm in TABLE_ONE_LEARNERS_LONGEST_FIRST:
            for rho_c in TABLE_ONE_RHO_C:
                hyper, steps = _learner_budget(algorithm, budget)
                planned.append(
                    _planned(algorithm, rho_c, seed, hyper, ("learner",), total_steps=steps)
                )
    return planned


GRID_EVAL_EVERY_EPISODES = 25  # periodic evaluations of grid runs (every 2,500 steps)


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
) -> PlannedRun:
    config = _grid_config(
        algorithm, rho_c, seed, hyperparameters, total_steps, evaluation=GRID_EVALUATION
    )
    return PlannedRun(name=_run_name(config), config=config, tags=("table-i", *tags))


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
# Name markers (inside the "[...]" of a run name) that the report reads back from runs.csv,
# which carries no config column: "k-obs" = observes steps-since-event, "rand<N>" = N extra
# randomised-start evaluation episodes.
OBSERVE_STEPS_MARKER = "k-obs"
STALE_MODEL_MARKER = "stale=model"  # x_bar rolled forward past the horizon
RANDOM_EPISODES_MARKER_PREFIX = "rand"
FEATURES_MARKER = "features"  # observation.kind = features
NORMALIZE_MARKER = "norm"  # observation.normalize
GUARD_MARKER_PREFIX = "guard="  # guard=k4, guard=e0.05, guard=k4+e0.05
REWARD_SCALE_MARKER_PREFIX = "rs="  # reward_scale != 1
TRAIN_NOISE_MARKER = "train-noise"  # randomised training starts (=<stds> unless the eval noise)
SEPARATE_NETWORKS_MARKER = "sep"  # PPO family with separate actor and critic networks


def _guard_marker(guard: dict[str, Any]) -> str | None:
    bounds = []
    if guard.get("max_steps_since_event") is not None:
        bounds.append(f"k{int(guard['max_steps_since_event'])}")
    if guard.get("max_tracking_error_m") is not None:
        bounds.append(f"e{float(guard['max_tracking_error_m']):g}")
    return GUARD_MARKER_PREFIX + "+".join(bounds) if bounds else None


def _train_noise_marker(scenario: dict[str, Any]) -> str | None:
    noise = scenario.get("train_initial_state_noise")
    if noise is None:
        return None
    evaluation_noise = scenario.get("initial_state_noise", ScenarioConfig().initial_state_noise)
    if [float(v) for v in noise] == [float(v) for v in evaluation_noise]:
        return TRAIN_NOISE_MARKER
    return TRAIN_NOISE_MARKER + "=" + "/".join(f"{float(v):g}" for v in noise)


def method_label(algorithm: str, config: dict[str, Any] | None) -> str:
    """The method a run is an instance of: its algorithm plus what makes it a different arm.

    ``config`` is a run's config JSON (``RunConfig.model_dump(mode="json")``). Markers: the
    baseline's setting (``periodic[k5]``, ``threshold[tracking_error=0.01]``,
    ``threshold[tracking_error_or_steps=0.01,k4]``, ``random[p=0.5]``), ``k-obs`` when the
    policy observes steps-since-event (``observation.steps_since_event``, or the
    ``scenario.observe_steps_since_event`` of configs stored before it), ``features`` and
    ``norm`` for the features observation and normalised observations, ``stale=model`` when
    x_bar rolls forward past the horizon, ``guard=k4``/``guard=e0.05``/``guard=k4+e0.05`` for
    the guard's bounds, ``train-noise`` for randomised training starts (``train-noise=<stds>``
    when they differ from the evaluation noise), ``rs=<scale>`` for a reward scale other than 1,
    ``sep`` for PPO with separate actor and critic networks,
    ``rand<N>`` when its final evaluation adds N randomised starts,
    ``v<V>t<N>`` with validation and test starts (the summary is then over the test starts),
    ``greedy``/``sample`` when the action selection is not ``auto``, ``re-eval`` for a
    re-evaluation of stored checkpoints (never averaged with the run it re-evaluates). Runs of one method differ only in seed, so only they may be
    averaged; the planned grids name their runs "<method label> rho_c=<rho_c> seed=<seed>".
    """
    config = config or {}
    hyper = config.get("hyperparameters") or {}
    parts: list[str] = []
    if algorithm == "periodic" and "period_steps" in hyper:
        parts.append(f"k{hyper['period_steps']}")
    elif algorithm == "threshold" and "variant" in hyper and "threshold" in hyper:
        parts.append(f"{hyper['variant']}={float(hyper['threshold']):g}")
        if hyper.get("max_steps") is not None:
            parts.append(f"k{int(hyper['max_steps'])}")
    elif algorithm == "random" and "trigger_probability" in hyper:
        parts.append(f"p={float(hyper['trigger_probability']):g}")
    scenario = config.get("scenario") or {}
    observation = config.get("observation") or {}
    # Stored configs from before ``observation`` keep the flag in the scenario (same label).
    if observation.get("steps_since_event") or scenario.get("observe_steps_since_event"):
        parts.append(OBSERVE_STEPS_MARKER)
    if observation.get("kind", "paper") != "paper":
        parts.append(FEATURES_MARKER)
    if observation.get("normalize"):
        parts.append(NORMALIZE_MARKER)
    if scenario.get("stale_prediction") == "model":
        parts.append(STALE_MODEL_MARKER)
    guard_marker = _guard_marker(config.get("guard") or {})
    if guard_marker:
        parts.append(guard_marker)
    train_noise_marker = _train_noise_marker(scenario)
    if train_noise_marker:
        parts.append(train_noise_marker)
    reward_scale = float(config.get("reward_scale", 1.0))
    if reward_scale != 1.0:
        parts.append(f"{REWARD_SCALE_MARKER_PREFIX}{reward_scale:g}")
    if hyper.get("separate_networks"):
        parts.append(SEPARATE_NETWORKS_MARKER)
    random_episodes = config.get("eval_random_episodes") or 0
    if random_episodes:
        parts.append(f"{RANDOM_EPISODES_MARKER_PREFIX}{random_episodes}")
    evaluation = config.get("evaluation") or {}
    validation, test = evaluation.get("validation_starts", 0), evaluation.get("test_starts", 0)
    if validation or test:
        parts.append(f"v{validation}t{test}")
    if evaluation.get("action_selection", "auto") != "auto":
        parts.append(str(evaluation["action_selection"]))
    if config.get("reevaluation"):
        parts.append(REEVALUATION_MARKER)
    return f"{algorithm}[{','.join(parts)}]" if parts else algorithm


def method_parts(algorithm: str, config: dict[str, Any] | None) -> dict[str, str | None]:
    """``method_label`` and the parts of it that tables group and filter by (API and CSV columns).

    - ``method``: the label itself;
    - ``baseline_setting``: a calibrated baseline's setting (``k5``, ``tracking_error=0.01``,
      ``tracking_error_or_steps=0.01,k4``, ``p=0.5``); None for learners and ``always``;
    - ``method_family``: the label without that setting (``periodic[v20t50]`` for
      ``periodic[k5,v20t50]``, the label itself for everything else): the runs among which a
      baseline's setting is calibrated;
    - ``observation``: ``paper`` (the paper's 12 numbers), ``k-obs`` (plus steps-since-event) or
      ``features``, with ``+norm`` when observations are normalised;
    - ``evaluation_protocol``: ``x0`` when the run has no test starts, else ``v<V>t<T>`` (the
      summary is over the test starts), with ``+rand<N>`` when the final evaluation adds N
      randomised starts.
    """
    config = config or {}
    hyper = config.get("hyperparameters") or {}
    method = method_label(algorithm, config)
    setting_label = method_label(algorithm, {"hyperparameters": hyper})
    # The label is "<algorithm>[<markers>]": what the hyperparameters alone add is the setting.
    setting = setting_label[len(algorithm) + 1 : -1] if setting_label != algorithm else None
    family = method_label(algorithm, {**config, "hyperparameters": {}}) if setting else method
    scenario = config.get("scenario") or {}
    observation_config = config.get("observation") or {}
    if observation_config.get("kind", "paper") != "paper":
        observation = FEATURES_MARKER
    elif observation_config.get("steps_since_event") or scenario.get("observe_steps_since_event"):
        observation = OBSERVE_STEPS_MARKER
    else:
        observation = "paper"
    if observation_config.get("normalize"):
        observation += f"+{NORMALIZE_MARKER}"
    evaluation = config.get("evaluation") or {}
    test, validation = evaluation.get("test_starts", 0), evaluation.get("validation_starts", 0)
    protocol = f"v{validation}t{test}" if test else "x0"
    if config.get("eval_random_episodes"):
        protocol += f"+{RANDOM_EPISODES_MARKER_PREFIX}{config['eval_random_episodes']}"
    return {
        "method": method,
        "baseline_setting": setting,
        "method_family": family,
        "observation": observation,
        "evaluation_protocol": protocol,
    }


def _run_name(config: RunConfig) -> str:
    label = method_label(config.algorithm, config.model_dump(mode="json"))
    return f"{label} rho_c={config.rho_c:g} seed={config.seed}"


GRID_NAMES: tuple[str, ...] = ("table1", "extended")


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
    if budget not in ("paper", "short"):
        raise ValueError("budget: must be 'paper' or 'short'")
    if not 1 <= seeds <= 100:
        raise ValueError("seeds: must be between 1 and 100")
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


def grid_runs(
    grid: str,
    budget: str = "paper",
    seeds: int = 3,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
) -> list[PlannedRun]:
    """The planned runs of a named grid: "table1" (the paper's Table I) or "extended"."""
    if grid == "table1":
        return table_one_runs(budget, seeds)
    if grid == "extended":
        return extended_runs(budget, seeds, learners)
    raise ValueError(f"grid: must be one of {', '.join(GRID_NAMES)}")


def _extended_learner(
    algorithm: str, rho_c: float, seed: int, budget: str, observe: bool, tags: tuple[str, ...]
) -> PlannedRun:
    hyper, steps = _learner_budget(algorithm, budget)
    return _extended(algorithm, rho_c, seed, hyper, ("learner", *tags), steps, observe=observe)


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
    return PlannedRun(name=_run_name(config), config=config, tags=("extended", *tags))


def reproduce_sweep_name(
    grid: str,
    budget: str,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
) -> str:
    """The sweep's name, shared by ``empc reproduce`` and ``POST /api/reproduce`` (resume key).

    The seed count is not part of it: planning the same grid with more seeds grows the sweep by
    the missing seeds' runs (``db.sweeps.ensure_sweep``), so going from 1 to 3 seeds never redoes
    seed 0.
    """
    if grid == "table1":
        return f"Reproduce Table I ({budget} budget)"
    if grid == "extended":
        # The order the learners are given in does not make another sweep.
        default = set(learners) == set(EXTENDED_DEFAULT_LEARNERS)
        chosen = "" if default else f", learners {','.join(sorted(learners))}"
        return f"Reproduce extended grid ({budget} budget{chosen})"
    raise ValueError(f"grid: must be one of {', '.join(GRID_NAMES)}")


def reproduce_grid_description(
    grid: str, budget: str, seeds: int, learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS
) -> dict[str, Any]:
    """The sweep's stored ``grid`` JSON: what was planned, for people reading the sweep."""
    if grid == "table1":
        return {
            "kind": "table-i",
            "budget": budget,
            "seeds": seeds,
            "algorithms": ["always", "periodic", "threshold", *TABLE_ONE_LEARNERS],
            "rho_c": list(TABLE_ONE_RHO_C),
        }
    if grid == "extended":
        return {
            "kind": "extended",
            "budget": budget,
            "seeds": seeds,
            "algorithms": ["always", "periodic", *learners],
            "rho_c": list(EXTENDED_RHO_C),
            "ablation_algorithms": list(ABLATION_LEARNERS),
            "ablation_rho_c": list(TABLE_ONE_RHO_C),
            "eval_random_episodes": EXTENDED_EVAL_RANDOM_EPISODES,
        }
    raise ValueError(f"grid: must be one of {', '.join(GRID_NAMES)}")

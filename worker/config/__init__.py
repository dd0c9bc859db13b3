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

from worker.config.algorithms import (
    ALGORITHMS,
    BUILTIN_ALGORITHM_NAMES,
    Location,
    algorithm_names,
    located_error,
    stochastic_policy_algorithms,
    validate_hyperparameters,
)

# Not ALGORITHM_NAMES and the like: reading those discovers the plugins, and a plugin's spec
# module may import this package (worker.config.plugins), so discovery waits for first use.
from worker.config.paths import PathConfig, SinePath, migrate_sine_fields

PAPER_INITIAL_STATE: tuple[float, float, float, float, float, float] = (
    0.0,  # l_x, m
    10.0,  # v_x, m/s
    0.0,  # l_y, m
    -0.0691,  # v_y, m/s
    0.2343,  # psi, rad
    -0.0123,  # r, rad/s
)

# Named parameter sets (worker/empc/vehicle.py holds their values): the MPC's vehicle, and how the
# simulated plant departs from it. The defaults are the paper's two sets.
VehiclePreset = Literal["paper", "light", "heavy"]
PlantMismatch = Literal["paper", "none", "low_friction"]

MAX_ABS_VALUE = 1e9  # anything larger is a typo or an attack, never a physical setting
# Seeds of randomised-start evaluation episodes: config.seed + this + i, apart from training seeds.
RANDOM_EVALUATION_SEED_OFFSET = 1_000_003


class StrictModel(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


def _non_finite_entries(value: Any, loc: Location = ()) -> list[tuple[Location, str, Any]]:
    """(location, message, value) of every NaN, inf or absurd magnitude inside nested lists and
    dicts (locations relative to ``value``)."""
    if isinstance(value, bool):
        return []
    if isinstance(value, int | float):
        if not math.isfinite(value):
            return [(loc, "must be a finite number", value)]
        if abs(value) > MAX_ABS_VALUE:
            return [(loc, f"magnitude above {MAX_ABS_VALUE:g}", value)]
        return []
    items: list[tuple[str | int, Any]] = []
    if isinstance(value, dict):
        items = list(value.items())
    elif isinstance(value, list | tuple):
        items = list(enumerate(value))
    return [entry for key, item in items for entry in _non_finite_entries(item, (*loc, key))]


def _non_negative_noise_schema(schema: dict[str, Any]) -> None:
    """The noise validator's rule in the JSON schema: every standard deviation is >= 0."""
    for name in ("initial_state_noise", "train_initial_state_noise", "measurement_noise_std"):
        prop = schema.get("properties", {}).get(name, {})
        for node in [prop, *prop.get("anyOf", [])]:
            for item in node.get("prefixItems", []):
                item["minimum"] = 0.0


class ScenarioConfig(StrictModel):
    """The path-following task: reference path, timing, initial state, termination."""

    model_config = ConfigDict(json_schema_extra=_non_negative_noise_schema)

    path: PathConfig = Field(
        default_factory=SinePath,
        description="The reference path, chosen by kind: sine (the paper's), double_lane_change "
        "(ISO 3888-1), constant_radius or waypoints; the tracking error is l_y - l_y_ref(l_x).",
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

    vehicle: VehiclePreset = Field(
        "paper",
        description="Parameter set of the vehicle the MPC predicts with: paper (1500 kg, the "
        "paper's values), light (1100 kg) or heavy (2200 kg); docs/scenarios.md lists them.",
    )
    plant_mismatch: PlantMismatch = Field(
        "paper",
        description="How the simulated plant differs from the MPC's vehicle: paper (the paper's "
        "mismatch: 10% lighter, CG 0.1 m forward, friction -5%, inertia and cornering +10%), "
        "none (the plant is the model) or low_friction (the paper's mismatch on a wet road, "
        "friction 60% of the model's).",
    )
    measurement_noise_std: tuple[float, float, float, float, float, float] | None = Field(
        None,
        description="Std of Gaussian noise added to the measured state x_hat (what the MPC "
        "solves from, the policy observes and the guard reads) at every step, drawn from the "
        "env's seeded generator; null: exact measurements (the paper). Costs, errors and traces "
        "stay those of the true state.",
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

    @field_validator("initial_state_noise", "train_initial_state_noise", "measurement_noise_std")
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


def _features_without_flag_schema(schema: dict[str, Any]) -> None:
    """The validator's rule in the JSON schema: no steps-since-event flag with ``features``."""
    schema["not"] = {
        "required": ["kind", "steps_since_event"],
        "properties": {"kind": {"const": "features"}, "steps_since_event": {"const": True}},
    }


class ObservationConfig(StrictModel):
    """What the trigger policy observes (``docs/simulation.md``, "Observations")."""

    model_config = ConfigDict(json_schema_extra=_features_without_flag_schema)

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

    @model_validator(mode="after")
    def _flag_with_paper_observation_only(self) -> ObservationConfig:
        if self.kind == "features" and self.steps_since_event:
            message = (
                "the features observation always holds the steps since the event; the flag "
                "extends the paper observation only"
            )
            raise located_error("ObservationConfig", [(("steps_since_event",), message, True)])
        return self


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
            return "sample" if algorithm in stochastic_policy_algorithms() else "greedy"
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

    algorithm: str = Field(
        ...,
        description="Trigger policy: "
        + ", ".join(BUILTIN_ALGORITHM_NAMES)
        + " or an installed plugin's (GET /api/algorithms lists them).",
    )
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
        moves to ``observation.steps_since_event`` (a true flag wins over the new field).
        Scenarios stored before ``scenario.path`` existed: ``migrate_sine_fields``.

        Here and not on ``ScenarioConfig``: the API checks submissions in strict JSON mode
        through models that nest ``ScenarioConfig``, and a model-level before-validator there
        would switch pydantic to Python mode, where a strict tuple refuses a JSON array."""
        if not isinstance(data, dict):
            return data
        if isinstance(data.get("scenario"), dict):
            data = {**data, "scenario": migrate_sine_fields(data["scenario"])}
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
            broken = {p.name: p for p in ALGORITHMS.unavailable_plugins()}.get(value)
            if broken is not None:
                raise ValueError(
                    f"algorithm {value!r} is an installed plugin that failed to load: "
                    f"{broken.reason}"
                )
            raise ValueError(f"unknown algorithm {value!r}; known: {', '.join(algorithm_names())}")
        return value

    @field_validator("hyperparameters")
    @classmethod
    def _finite_hyperparameters(cls, value: dict[str, Any]) -> dict[str, Any]:
        refused = _non_finite_entries(value)
        if refused:
            raise located_error("RunConfig", refused)
        return value

    @model_validator(mode="after")
    def _resolve_hyperparameters(self) -> RunConfig:
        try:
            resolved = validate_hyperparameters(self.algorithm, self.hyperparameters)
        except ValidationError as error:
            # The hyperparameter model's locations, under "hyperparameters".
            raise located_error(
                "RunConfig",
                [
                    (("hyperparameters", *item["loc"]), _message(item), item.get("input"))
                    for item in error.errors()
                ],
            ) from None
        # Store the complete set so that a stored run says exactly what it ran with.
        object.__setattr__(self, "hyperparameters", resolved.model_dump(mode="json"))
        return self

    @model_validator(mode="after")
    def _consistent_evaluation(self) -> RunConfig:
        if (
            self.evaluation.action_selection == "sample"
            and self.algorithm not in stochastic_policy_algorithms()
            and self.algorithm in ALGORITHMS
            and ALGORITHMS[self.algorithm].learned
        ):
            message = (
                "'sample' needs a stochastic policy ("
                + ", ".join(stochastic_policy_algorithms())
                + f"); {self.algorithm} acts greedily on its Q values"
            )
            raise located_error(
                "RunConfig", [(("evaluation", "action_selection"), message, "sample")]
            )
        if self.reevaluation is not None and not ALGORITHMS[self.algorithm].learned:
            message = "only learned runs have checkpoints to re-evaluate"
            raise located_error("RunConfig", [(("reevaluation",), message, None)])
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


def _message(item: Any) -> str:
    """An error's message without pydantic's "Value error, " prefix (a validator's own text)."""
    return str(item["msg"]).removeprefix("Value error, ")


def validation_error_location(error: ValidationError) -> tuple[str, str]:
    """(dotted field location, message) of the first error of a RunConfig validation.

    Every rule raises with its field's location (``located_error``), so the location is
    pydantic's own; "config" when an error concerns the whole config.
    """
    first = error.errors()[0]
    where = ".".join(str(part) for part in first["loc"]) or "config"
    return where, _message(first)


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

"""Hyperparameter models of every trigger-policy algorithm, by algorithm name.

Light on purpose (pydantic only): the REST API imports this to validate submitted runs and to
generate the browser's form (``/api/algorithms``), and must not pull torch or casadi.

Defaults follow the paper (Section V-A) and ``docs/paper.md``. Every field has
bounds and a description so the form can be generated from the JSON schema.

``ALGORITHMS`` holds the built-in algorithms and, once it is first read, the installed
trigger-policy plugins (``worker.config.plugins``, ``docs/plugins.md``); ``ALGORITHM_NAMES``,
``BASELINE_ALGORITHMS`` and ``STOCHASTIC_POLICY_ALGORITHMS`` are computed from it on first use.
"""

from __future__ import annotations

import importlib
import threading
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

Location = tuple[str | int, ...]


def located_error(title: str, errors: list[tuple[Location, str, Any]]) -> ValidationError:
    """A ValidationError of (location, message, input) entries.

    Raised inside a validator, pydantic keeps the locations (relative to what the validator
    validates) and the message as given: a cross-field rule names the field it refuses, and no
    caller ever parses a message for a field name.
    """
    return ValidationError.from_exception_data(
        title,
        [
            InitErrorDetails(type=PydanticCustomError("value_error", message), loc=loc, input=value)
            for loc, message, value in errors
        ],
    )


class Hyperparameters(BaseModel):
    """Base of every algorithm's hyperparameters: strict, finite, no unknown fields."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


# --- baselines ---------------------------------------------------------------------------


class AlwaysHyperparameters(Hyperparameters):
    """Time-triggered MPC: re-solve at every step. No hyperparameters."""


class PeriodicHyperparameters(Hyperparameters):
    period_steps: int = Field(
        2, ge=1, le=1000, description="Trigger every k-th step (k = 1 is always)."
    )


THRESHOLD_VARIANTS: tuple[str, ...] = (
    "tracking_error",
    "state_deviation",
    "tracking_error_or_steps",
)


def _threshold_schema(schema: dict[str, Any]) -> None:
    """The validator's rule in the JSON schema: ``max_steps`` exactly with its variant."""
    with_steps = {
        "properties": {"variant": {"const": "tracking_error_or_steps"}},
        "required": ["variant"],
    }
    schema["if"] = with_steps
    schema["then"] = {"required": ["max_steps"], "properties": {"max_steps": {"type": "integer"}}}
    schema["else"] = {"properties": {"max_steps": {"type": "null"}}}


class ThresholdHyperparameters(Hyperparameters):
    variant: str = Field(
        "tracking_error",
        pattern="^(" + "|".join(THRESHOLD_VARIANTS) + ")$",
        description=(
            "tracking_error: trigger when the squared tracking error exceeds the threshold; "
            "state_deviation: trigger when ||x_hat - x_bar|| exceeds it; "
            "tracking_error_or_steps: trigger when the squared tracking error exceeds the "
            "threshold or max_steps steps have passed since the last solve."
        ),
    )
    threshold: float = Field(0.01, gt=0.0, le=1e6, description="Trigger threshold.")
    max_steps: int | None = Field(
        None,
        ge=1,
        le=1000,
        description="tracking_error_or_steps only (required there): also trigger once this "
        "many steps have passed since the last successful solve.",
    )

    model_config = ConfigDict(json_schema_extra=_threshold_schema)

    @model_validator(mode="after")
    def _max_steps_with_its_variant(self) -> ThresholdHyperparameters:
        with_steps = self.variant == "tracking_error_or_steps"
        if with_steps and self.max_steps is None:
            message = "required with variant tracking_error_or_steps"
        elif not with_steps and self.max_steps is not None:
            message = "only used by variant tracking_error_or_steps"
        else:
            return self
        raise located_error("ThresholdHyperparameters", [(("max_steps",), message, self.max_steps)])


class RandomHyperparameters(Hyperparameters):
    trigger_probability: float = Field(
        0.5, ge=0.0, le=1.0, description="Bernoulli p of triggering."
    )


# --- learned -----------------------------------------------------------------------------


class NetworkHyperparameters(Hyperparameters):
    hidden_sizes: list[Annotated[int, Field(ge=1, le=4096)]] = Field(
        default_factory=lambda: [128, 128, 128],
        min_length=1,
        max_length=8,
        description="Fully connected hidden layer sizes (paper: 128-128-128).",
    )
    learning_rate: float = Field(
        1e-4, gt=0.0, le=1.0, description="Adam learning rate (paper 1e-4)."
    )
    gamma: float = Field(0.99, ge=0.0, le=1.0, description="Discount factor (paper 0.99).")


class DDQNHyperparameters(NetworkHyperparameters):
    batch_size: int = Field(64, ge=1, le=4096, description="Minibatch size (paper 64).")
    buffer_size: int = Field(
        5000, ge=10, le=10_000_000, description="Replay buffer size (paper 5000)."
    )
    learning_starts: int = Field(
        200, ge=0, le=10_000_000, description="Env steps before the first update."
    )
    train_freq: int = Field(1, ge=1, le=10_000, description="Env steps between gradient updates.")
    gradient_steps: int = Field(1, ge=1, le=1000, description="Gradient steps per update.")
    target_update_interval: int = Field(
        1000,
        ge=1,
        le=10_000_000,
        description="Env steps between target-network copies (paper 1000).",
    )
    exploration_initial_eps: float = Field(1.0, ge=0.0, le=1.0, description="Initial epsilon.")
    exploration_final_eps: float = Field(0.01, ge=0.0, le=1.0, description="Final epsilon.")
    exploration_steps: int = Field(
        5000,
        ge=1,
        le=10_000_000,
        description="Steps over which epsilon decays linearly (paper 5000).",
    )


class PERHyperparameters(DDQNHyperparameters):
    buffer_size: int = Field(
        10_000, ge=10, le=10_000_000, description="Replay buffer size (PER code 10000)."
    )
    per_alpha: float = Field(0.6, ge=0.0, le=1.0, description="Priority exponent alpha (0.6).")
    per_beta_start: float = Field(
        0.4, ge=0.0, le=1.0, description="Initial importance exponent beta."
    )
    per_beta_steps: int = Field(
        30_000, ge=1, le=10_000_000, description="Steps over which beta anneals to 1.0 (30000)."
    )
    per_eps: float = Field(1e-5, gt=0.0, le=1.0, description="Added to |TD error| for priorities.")


class RecurrentQHyperparameters(DDQNHyperparameters):
    hidden_sizes: list[Annotated[int, Field(ge=1, le=4096)]] = Field(
        default_factory=lambda: [128, 128],
        min_length=0,
        max_length=8,
        description="FC layers before the LSTM (paper: the LSTM replaces the last FC layer).",
    )
    train_freq: int = Field(
        4,
        ge=1,
        le=10_000,
        description=(
            "Env steps between gradient updates; each update trains batch_size x sequence_length "
            "steps, so 4 replays each transition about as often as DDQN's 1 with batch 64."
        ),
    )
    lstm_hidden_size: int = Field(128, ge=1, le=4096, description="LSTM units (paper 128).")
    sequence_length: int = Field(
        20, ge=1, le=1000, description="Steps per training sequence after burn-in."
    )
    burn_in: int = Field(
        10, ge=0, le=1000, description="Steps replayed only to warm the hidden state."
    )
    batch_size: int = Field(16, ge=1, le=4096, description="Sequences per minibatch.")


class RecurrentPERHyperparameters(RecurrentQHyperparameters):
    buffer_size: int = Field(
        10_000, ge=10, le=10_000_000, description="Replay capacity in transitions."
    )
    per_alpha: float = Field(0.6, ge=0.0, le=1.0, description="Priority exponent alpha (0.6).")
    per_beta_start: float = Field(
        0.4, ge=0.0, le=1.0, description="Initial importance exponent beta."
    )
    per_beta_steps: int = Field(
        30_000, ge=1, le=10_000_000, description="Steps to anneal beta to 1.0."
    )
    per_eps: float = Field(1e-5, gt=0.0, le=1.0, description="Added to |TD error| for priorities.")


class PPOHyperparameters(NetworkHyperparameters):
    learning_rate: float = Field(3e-4, gt=0.0, le=1.0, description="Adam learning rate.")
    n_steps: int = Field(500, ge=2, le=1_000_000, description="Env steps per rollout (5 episodes).")
    batch_size: int = Field(100, ge=2, le=1_000_000, description="Minibatch size.")
    n_epochs: int = Field(10, ge=1, le=1000, description="Optimisation epochs per rollout.")
    gae_lambda: float = Field(0.95, ge=0.0, le=1.0, description="GAE lambda.")
    clip_range: float = Field(0.2, gt=0.0, le=1.0, description="PPO clipping epsilon.")
    ent_coef: float = Field(0.0, ge=0.0, le=10.0, description="Entropy bonus coefficient.")
    separate_networks: bool = Field(
        False,
        description="Separate actor and critic networks: no shared features extractor "
        "(ppo_lstm: its FC layers; the LSTMs are separate either way). ppo's actor and critic "
        "MLPs are separate already, so for ppo this only unshares the parameter-free flatten "
        "layer.",
    )


class RecurrentPPOHyperparameters(PPOHyperparameters):
    lstm_hidden_size: int = Field(128, ge=1, le=4096, description="LSTM units (paper 128).")
    hidden_sizes: list[Annotated[int, Field(ge=1, le=4096)]] = Field(
        default_factory=lambda: [128, 128],
        min_length=0,
        max_length=8,
        description="FC layers before the LSTM (paper: LSTM replaces the last FC layer).",
    )


class SACHyperparameters(NetworkHyperparameters):
    learning_rate: float = Field(3e-4, gt=0.0, le=1.0, description="Adam learning rate.")
    batch_size: int = Field(64, ge=1, le=4096, description="Minibatch size (paper 64).")
    buffer_size: int = Field(5000, ge=10, le=10_000_000, description="Replay buffer size.")
    learning_starts: int = Field(
        200, ge=0, le=10_000_000, description="Env steps before updates start."
    )
    tau: float = Field(0.005, gt=0.0, le=1.0, description="Polyak factor of the target critics.")
    target_entropy_ratio: float = Field(
        0.7,
        gt=0.0,
        le=1.0,
        description=(
            "Target entropy as a fraction of log|A|. The paper's 0.98 is too high for two actions: "
            "it forces a near-uniform policy; 0.7 is used in practice."
        ),
    )


class LSTDQHyperparameters(Hyperparameters):
    gamma: float = Field(0.99, ge=0.0, le=1.0, description="Discount factor.")
    ridge: float = Field(1e-5, gt=0.0, le=1e3, description="Ridge term added to the LSTD-Q matrix.")
    batch_episodes: int = Field(
        5, ge=1, le=10_000, description="Episodes collected per LSTD-Q solve."
    )
    exploration_initial_eps: float = Field(1.0, ge=0.0, le=1.0, description="Initial epsilon.")
    exploration_final_eps: float = Field(0.05, ge=0.0, le=1.0, description="Final epsilon.")
    exploration_steps: int = Field(20_000, ge=1, le=10_000_000, description="Epsilon decay steps.")


@dataclass(frozen=True)
class PluginOrigin:
    """Where a plugin's algorithm comes from (``AlgorithmSpec.plugin``)."""

    distribution: str | None  # the installed package ("empc-error-growth"), when known
    entry_point: str  # "empc_error_growth.spec:plugin"
    implementation: str  # "empc_error_growth.policy:ErrorGrowthTrigger"

    def load_implementation(self) -> Any:
        """Import the policy class: the heavy part, done only where a run builds the policy."""
        module_name, _, attribute = self.implementation.partition(":")
        module = importlib.import_module(module_name)
        try:
            return getattr(module, attribute)
        except AttributeError:
            raise ImportError(f"{module_name} has no attribute {attribute!r}") from None


# The kinds of method an algorithm belongs to (``AlgorithmSpec.family``).
ALGORITHM_FAMILIES: tuple[str, ...] = (
    "baseline",  # a fixed rule that trains nothing (always, periodic, threshold, random)
    "lstd",  # linear Q-function by batch least-squares temporal differences (LSTD-Q)
    "value",  # a learned Q network, acting greedily (the DDQN variants)
    "policy_gradient",  # an on-policy stochastic policy with a value baseline (PPO variants)
    "actor_critic",  # an off-policy stochastic actor with learned critics (discrete SAC)
    "other",  # a plugin's method that fits none of these
)
# Where plugins sort when they declare no order: after every built-in algorithm.
PLUGIN_DEFAULT_ORDER = 1000


class AlgorithmSpec(BaseModel):
    """What the API and the browser need to know about one algorithm."""

    model_config = ConfigDict(frozen=True, arbitrary_types_allowed=True)

    name: str
    description: str
    learned: bool
    hyperparameters: type[Hyperparameters]
    default_total_steps: int
    # The learned policy is a distribution over actions (PPO, discrete SAC): evaluation samples
    # from it under ``evaluation.action_selection = "auto"``, as the paper's authors did.
    stochastic_policy: bool = False
    plugin: PluginOrigin | None = None  # None: built in
    # Metadata, declared here once and served by /api/algorithms: the label people read, the
    # place in every list and table (ascending; plugins after the built-ins), the kind of method
    # (one of ALGORITHM_FAMILIES), the measured wall time of one run at the paper budget (None:
    # not measured, or a baseline, which trains nothing; the grid planners' claim order, in
    # worker.config.grids) and the tiny hyperparameters tests train it with.
    display_name: str
    order: int
    family: str
    paper_budget_seconds: float | None = None
    test_hyperparameters: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _known_family(self) -> AlgorithmSpec:
        if self.family not in ALGORITHM_FAMILIES:
            raise ValueError(f"family: must be one of {', '.join(ALGORITHM_FAMILIES)}")
        return self


PAPER_OFF_POLICY_STEPS = 50_000  # about 500 episodes of 100 steps (paper Section V-A)
PAPER_ON_POLICY_STEPS = 100_000  # 1000 episodes of 100 steps

# Measured wall time of one run at its algorithm's paper budget (default_total_steps: 50,000 env
# steps off-policy, 100,000 PPO), in seconds, under the Table I grid's protocol (x0 + 20
# validation + 50 test starts, an evaluation every 25 episodes), on the 2-core development
# machine running 2 workers: the medians of the succeeded runs of the Table I sweep, rounded
# (wall_time_s in docs/results/runs.csv; "Timing" in docs/results.md). Only the order and the
# rough ratios matter: they set the grids' claim order (worker.config.grids.expected_priority).
#
# Test-size hyperparameters: small networks and short schedules with which every algorithm
# updates within 300 steps of 20-step episodes (tests/agents/test_agents_all_algorithms.py).
TINY_DDQN: dict[str, Any] = {
    "hidden_sizes": [16, 16],
    "learning_starts": 50,
    "buffer_size": 500,
    "target_update_interval": 50,
    "exploration_steps": 200,
}
TINY_RECURRENT_DDQN: dict[str, Any] = {
    "hidden_sizes": [16],
    "lstm_hidden_size": 8,
    "learning_starts": 50,
    "buffer_size": 500,
    "sequence_length": 5,
    "burn_in": 3,
    "batch_size": 4,
    "target_update_interval": 50,
    "exploration_steps": 200,
}

BUILTIN_ALGORITHMS: dict[str, AlgorithmSpec] = {
    spec.name: spec
    for spec in [
        AlgorithmSpec(
            name="always",
            description="Time-triggered MPC: solve at every step.",
            learned=False,
            hyperparameters=AlwaysHyperparameters,
            default_total_steps=100,
            display_name="always",
            order=0,
            family="baseline",
        ),
        AlgorithmSpec(
            name="periodic",
            description="Solve every k-th step, replay the plan between.",
            learned=False,
            hyperparameters=PeriodicHyperparameters,
            default_total_steps=100,
            display_name="periodic",
            order=1,
            family="baseline",
        ),
        AlgorithmSpec(
            name="threshold",
            description="Trigger when the tracking error or state deviation exceeds a threshold.",
            learned=False,
            hyperparameters=ThresholdHyperparameters,
            default_total_steps=100,
            display_name="threshold",
            order=3,
            family="baseline",
        ),
        AlgorithmSpec(
            name="random",
            description="Trigger with a fixed Bernoulli probability.",
            learned=False,
            hyperparameters=RandomHyperparameters,
            default_total_steps=100,
            display_name="random",
            order=2,
            family="baseline",
        ),
        AlgorithmSpec(
            name="lstdq",
            description="Linear Q with batch LSTD-Q solves (the authors' earlier work).",
            learned=True,
            hyperparameters=LSTDQHyperparameters,
            default_total_steps=PAPER_OFF_POLICY_STEPS,
            display_name="LSTDQ",
            order=4,
            family="lstd",
            paper_budget_seconds=120.0,
            test_hyperparameters={"batch_episodes": 2, "exploration_steps": 200},
        ),
        AlgorithmSpec(
            name="ddqn",
            description="Double DQN.",
            learned=True,
            hyperparameters=DDQNHyperparameters,
            default_total_steps=PAPER_OFF_POLICY_STEPS,
            display_name="DDQN",
            order=6,
            family="value",
            paper_budget_seconds=180.0,
            test_hyperparameters=TINY_DDQN,
        ),
        AlgorithmSpec(
            name="ddqn_per",
            description="Double DQN with prioritized experience replay.",
            learned=True,
            hyperparameters=PERHyperparameters,
            default_total_steps=PAPER_OFF_POLICY_STEPS,
            display_name="DDQN+PER",
            order=7,
            family="value",
            paper_budget_seconds=180.0,  # not measured (in no grid): as ddqn
            test_hyperparameters={**TINY_DDQN, "per_beta_steps": 300},
        ),
        AlgorithmSpec(
            name="ddqn_lstm",
            description="Double DQN with an LSTM Q network (sequence replay).",
            learned=True,
            hyperparameters=RecurrentQHyperparameters,
            default_total_steps=PAPER_OFF_POLICY_STEPS,
            display_name="DDQN+LSTM",
            order=8,
            family="value",
            paper_budget_seconds=420.0,  # not measured (in no grid): as ddqn_lstm_per
            test_hyperparameters=TINY_RECURRENT_DDQN,
        ),
        AlgorithmSpec(
            name="ddqn_lstm_per",
            description="Recurrent Double DQN with prioritized sequences.",
            learned=True,
            hyperparameters=RecurrentPERHyperparameters,
            default_total_steps=PAPER_OFF_POLICY_STEPS,
            display_name="DDQN+LSTM+PER",
            order=9,
            family="value",
            paper_budget_seconds=420.0,
            test_hyperparameters=TINY_RECURRENT_DDQN,
        ),
        AlgorithmSpec(
            name="ppo",
            description="Proximal Policy Optimization (clipped surrogate).",
            learned=True,
            hyperparameters=PPOHyperparameters,
            default_total_steps=PAPER_ON_POLICY_STEPS,
            stochastic_policy=True,
            display_name="PPO",
            order=10,
            family="policy_gradient",
            paper_budget_seconds=240.0,
            test_hyperparameters={
                "hidden_sizes": [16, 16],
                "n_steps": 100,
                "batch_size": 50,
                "n_epochs": 2,
            },
        ),
        AlgorithmSpec(
            name="ppo_lstm",
            description="Recurrent PPO (LSTM policy and value).",
            learned=True,
            hyperparameters=RecurrentPPOHyperparameters,
            default_total_steps=PAPER_ON_POLICY_STEPS,
            stochastic_policy=True,
            display_name="PPO+LSTM",
            order=11,
            family="policy_gradient",
            paper_budget_seconds=510.0,
            test_hyperparameters={
                "hidden_sizes": [16],
                "lstm_hidden_size": 8,
                "n_steps": 100,
                "batch_size": 50,
                "n_epochs": 2,
            },
        ),
        AlgorithmSpec(
            name="sac",
            description="Soft Actor-Critic for discrete actions (Christodoulou 2019).",
            learned=True,
            hyperparameters=SACHyperparameters,
            default_total_steps=PAPER_OFF_POLICY_STEPS,
            stochastic_policy=True,
            display_name="SAC",
            order=5,
            family="actor_critic",
            paper_budget_seconds=380.0,
            test_hyperparameters={
                "hidden_sizes": [16, 16],
                "learning_starts": 50,
                "buffer_size": 500,
            },
        ),
    ]
}

BUILTIN_ALGORITHM_NAMES: tuple[str, ...] = tuple(BUILTIN_ALGORITHMS)


class AlgorithmRegistry(Mapping[str, AlgorithmSpec]):
    """The built-in algorithms, then the installed plugins, by name.

    Plugins are discovered on the first read, once per process: importing this module stays
    cheap, and a plugin's spec module may import ``worker.config`` without a cycle. While
    discovery runs (a plugin module reading the registry at import) only built-ins are seen.
    """

    def __init__(self, builtin: dict[str, AlgorithmSpec]) -> None:
        self._builtin = builtin
        self._merged: dict[str, AlgorithmSpec] | None = None
        self._unavailable: tuple[Any, ...] = ()
        self._lock = threading.RLock()
        self._discovering = False

    def _all(self) -> dict[str, AlgorithmSpec]:
        merged = self._merged
        if merged is not None:
            return merged
        with self._lock:
            if self._merged is not None:
                return self._merged
            if self._discovering:
                return self._builtin
            self._discovering = True
            try:
                from worker.config.plugins import discover_plugins

                found = discover_plugins(set(self._builtin))
            finally:
                self._discovering = False
            self._unavailable = found.unavailable
            self._merged = {**self._builtin, **found.available}
            return self._merged

    def __getitem__(self, name: str) -> AlgorithmSpec:
        return self._all()[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())

    def __contains__(self, name: object) -> bool:
        return name in self._all()

    def unavailable_plugins(self) -> tuple[Any, ...]:
        """``worker.config.plugins.UnavailablePlugin`` of every plugin that failed to load."""
        self._all()
        return self._unavailable

    def rediscover(self) -> None:
        """Forget what was discovered: the next read looks for plugins again (tests)."""
        with self._lock:
            self._merged = None
            self._unavailable = ()


ALGORITHMS = AlgorithmRegistry(BUILTIN_ALGORITHMS)

if TYPE_CHECKING:  # computed from ALGORITHMS on first use (module __getattr__ below)
    ALGORITHM_NAMES: tuple[str, ...]
    BASELINE_ALGORITHMS: tuple[str, ...]
    STOCHASTIC_POLICY_ALGORITHMS: tuple[str, ...]


def algorithm_names() -> tuple[str, ...]:
    return tuple(ALGORITHMS)


def baseline_algorithms() -> tuple[str, ...]:
    return tuple(n for n, s in ALGORITHMS.items() if not s.learned)


def stochastic_policy_algorithms() -> tuple[str, ...]:
    return tuple(n for n, s in ALGORITHMS.items() if s.stochastic_policy)


_DERIVED_NAMES = {
    "ALGORITHM_NAMES": algorithm_names,
    "BASELINE_ALGORITHMS": baseline_algorithms,
    "STOCHASTIC_POLICY_ALGORITHMS": stochastic_policy_algorithms,
}


def __getattr__(name: str) -> Any:
    # Module attributes computed on first access, so that importing this module never
    # discovers plugins; ``from worker.hyperparams import ALGORITHM_NAMES`` discovers them.
    if name in _DERIVED_NAMES:
        return _DERIVED_NAMES[name]()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def validate_hyperparameters(algorithm: str, values: dict[str, Any]) -> Hyperparameters:
    """Validate ``values`` against ``algorithm``'s model (raises pydantic ValidationError)."""
    return ALGORITHMS[algorithm].hyperparameters.model_validate(values)

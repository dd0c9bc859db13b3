"""What every algorithm declares: the hyperparameter base models and ``AlgorithmSpec``.

The types shared by the built-in algorithms' modules (``worker.config.algorithms``) and the
plugins (``worker.config.plugins``); light on purpose (pydantic only) and importing nothing of
the project, so both import it without a cycle.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Annotated, Any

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
    "imitation",  # a policy fitted to a teacher's choices (DAgger over a lookahead teacher)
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
    # Metadata, declared once with the algorithm; /api/algorithms serves the first three.
    display_name: str  # the label people read
    order: int  # place in every list and table, ascending (plugins after the built-ins)
    family: str  # the kind of method, one of ALGORITHM_FAMILIES
    # Wall time of one run at the paper budget (default_total_steps), in seconds, under the
    # Table I grid's protocol (x0 + 20 validation + 50 test starts, an evaluation every 25
    # episodes), measured on the 2-core development machine running 2 workers: the medians of
    # the succeeded runs of the Table I sweep, rounded (wall_time_s in docs/results/runs.csv;
    # "Timing" in docs/results.md). None: a baseline (it trains nothing) or not measured. Only
    # the order and the rough ratios matter: they set the grids' claim order
    # (worker.config.grids.expected_priority).
    paper_budget_seconds: float | None = None
    # Tiny hyperparameters tests train it with: small networks and short schedules with which
    # it updates within 300 steps of 20-step episodes (tests/agents/test_agents_all_algorithms.py).
    test_hyperparameters: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _known_family(self) -> AlgorithmSpec:
        if self.family not in ALGORITHM_FAMILIES:
            raise ValueError(f"family: must be one of {', '.join(ALGORITHM_FAMILIES)}")
        return self


PAPER_OFF_POLICY_STEPS = 50_000  # about 500 episodes of 100 steps (paper Section V-A)
PAPER_ON_POLICY_STEPS = 100_000  # 1000 episodes of 100 steps

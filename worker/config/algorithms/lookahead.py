"""The lookahead trigger: a rollout policy over a base rule (beyond the paper).

With ``model = plant`` it is clairvoyant (a bound, never deployable); ``nominal`` simulates the
MPC's own prediction model and is deployable at the price of many simulated steps per decision.
"""

from __future__ import annotations

from pydantic import Field, model_validator

from worker.config.algorithm_spec import AlgorithmSpec, Hyperparameters, located_error
from worker.config.algorithms.baselines import THRESHOLD_VARIANTS

LOOKAHEAD_MODELS: tuple[str, ...] = ("plant", "nominal")
LOOKAHEAD_BASE_RULES: tuple[str, ...] = ("threshold", "periodic")


class LookaheadHyperparameters(Hyperparameters):
    """Rollout trigger (beyond the paper): at each step simulate solving and skipping, each
    followed by a base rule, and take the cheaper (tracking cost plus rho_c per solve)."""

    model: str = Field(
        "plant",
        pattern="^(" + "|".join(LOOKAHEAD_MODELS) + ")$",
        description="plant: simulate the true plant from the true state (clairvoyant: a BOUND, "
        "not deployable); nominal: simulate the MPC's own prediction model from the measured "
        "state (deployable, at many simulated steps per decision).",
    )
    passes: int = Field(
        1,
        ge=1,
        le=4,
        description="Pass k uses the (k-1)-pass lookahead as its base rule (rollout of the "
        "rollout); each pass multiplies the simulated steps by about the episode length.",
    )
    horizon_steps: int | None = Field(
        None,
        ge=1,
        le=10_000,
        description="Steps of the base rule simulated after each choice; null = to the "
        "episode's end.",
    )
    base_rule: str = Field(
        "threshold",
        pattern="^(" + "|".join(LOOKAHEAD_BASE_RULES) + ")$",
        description="The base rule followed after each choice: threshold (base_variant, "
        "base_threshold, base_max_steps) or periodic (base_period_steps; 1 is always).",
    )
    base_variant: str = Field(
        "tracking_error",
        pattern="^(" + "|".join(THRESHOLD_VARIANTS) + ")$",
        description="Threshold base only: the variant of the threshold rule.",
    )
    base_threshold: float = Field(
        0.0025,
        gt=0.0,
        le=1e6,
        description="Threshold base only: its threshold (default: e^2 > 0.0025, the calibrated "
        "rule at rho_c = 0.01).",
    )
    base_max_steps: int | None = Field(
        None,
        ge=1,
        le=1000,
        description="Threshold base with variant tracking_error_or_steps only (required there).",
    )
    base_period_steps: int = Field(
        1, ge=1, le=1000, description="Periodic base only: its period (1 = always)."
    )

    @model_validator(mode="after")
    def _base_max_steps_with_its_variant(self) -> LookaheadHyperparameters:
        with_steps = (
            self.base_rule == "threshold" and self.base_variant == "tracking_error_or_steps"
        )
        if with_steps and self.base_max_steps is None:
            message = "required with base_variant tracking_error_or_steps"
        elif not with_steps and self.base_max_steps is not None:
            message = "only used by a threshold base with base_variant tracking_error_or_steps"
        else:
            return self
        raise located_error(
            "LookaheadHyperparameters", [(("base_max_steps",), message, self.base_max_steps)]
        )


SPECS: tuple[AlgorithmSpec, ...] = (
    AlgorithmSpec(
        name="lookahead",
        description="Rollout trigger: simulate solve and skip, each followed by a base rule, "
        "take the cheaper. model plant is clairvoyant (a bound, not deployable); nominal "
        "uses the MPC's model (deployable).",
        learned=False,
        hyperparameters=LookaheadHyperparameters,
        default_total_steps=100,
        display_name="lookahead",
        # After every learner: a bound (plant) or a computation-heavy reference (nominal).
        order=12,
        family="baseline",
    ),
)

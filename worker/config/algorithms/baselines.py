"""The baselines: fixed trigger rules that train nothing (always, periodic, threshold, random)."""

from __future__ import annotations

from typing import Any

from pydantic import ConfigDict, Field, model_validator

from worker.config.algorithm_spec import AlgorithmSpec, Hyperparameters, located_error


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


SPECS: tuple[AlgorithmSpec, ...] = (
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
)

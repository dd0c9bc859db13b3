"""The plugin's metadata: read by ``empc run``, ``/api/algorithms`` and the New-run form.

Keep this module light (pydantic and ``worker.config`` only): the REST API imports it to list
and validate the algorithm and must not pull torch, casadi or the policy's own dependencies.
"""

from __future__ import annotations

from pydantic import Field

from worker.config.algorithms import Hyperparameters
from worker.config.plugins import TriggerPolicyPlugin


class ErrorGrowthHyperparameters(Hyperparameters):
    """Every field has a default, bounds and a description: the form is generated from them."""

    growth_m: float = Field(
        0.05,
        gt=0.0,
        le=100.0,
        description="Solve when |tracking error| grew by this much since the last solve (m).",
    )
    max_steps: int = Field(
        5,
        ge=1,
        le=1000,
        description="Also solve once the plan in force is this many steps old.",
    )


plugin = TriggerPolicyPlugin(
    description="Solve when the tracking error grew by growth_m since the last solve, "
    "or every max_steps steps.",
    hyperparameters=ErrorGrowthHyperparameters,
    policy="empc_error_growth.policy:ErrorGrowthTrigger",
)

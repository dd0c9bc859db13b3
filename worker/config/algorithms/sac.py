"""Soft Actor-Critic for discrete actions: an off-policy stochastic actor and twin critics."""

from __future__ import annotations

from pydantic import Field

from worker.config.algorithm_spec import (
    PAPER_OFF_POLICY_STEPS,
    AlgorithmSpec,
    NetworkHyperparameters,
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


SPECS: tuple[AlgorithmSpec, ...] = (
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
)

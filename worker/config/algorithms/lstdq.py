"""LSTD-Q: a linear Q-function from batch least-squares temporal-difference solves."""

from __future__ import annotations

from pydantic import Field

from worker.config.algorithm_spec import PAPER_OFF_POLICY_STEPS, AlgorithmSpec, Hyperparameters


class LSTDQHyperparameters(Hyperparameters):
    gamma: float = Field(0.99, ge=0.0, le=1.0, description="Discount factor.")
    ridge: float = Field(1e-5, gt=0.0, le=1e3, description="Ridge term added to the LSTD-Q matrix.")
    batch_episodes: int = Field(
        5, ge=1, le=10_000, description="Episodes collected per LSTD-Q solve."
    )
    exploration_initial_eps: float = Field(1.0, ge=0.0, le=1.0, description="Initial epsilon.")
    exploration_final_eps: float = Field(0.05, ge=0.0, le=1.0, description="Final epsilon.")
    exploration_steps: int = Field(20_000, ge=1, le=10_000_000, description="Epsilon decay steps.")


SPECS: tuple[AlgorithmSpec, ...] = (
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
)

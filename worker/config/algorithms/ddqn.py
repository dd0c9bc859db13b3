"""Double DQN and its variants: prioritized replay, an LSTM Q network, both."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field

from worker.config.algorithm_spec import (
    PAPER_OFF_POLICY_STEPS,
    AlgorithmSpec,
    NetworkHyperparameters,
)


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


# Test-size hyperparameters (AlgorithmSpec.test_hyperparameters) of the variants.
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

SPECS: tuple[AlgorithmSpec, ...] = (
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
)

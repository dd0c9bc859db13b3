"""PPO (clipped surrogate) and recurrent PPO: on-policy stochastic policies."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from worker.config.algorithm_spec import (
    PAPER_ON_POLICY_STEPS,
    AlgorithmSpec,
    NetworkHyperparameters,
)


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


SPECS: tuple[AlgorithmSpec, ...] = (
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
)

"""Torch network pieces shared by the agents that do not come from stable-baselines3."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch as th
from torch import nn


def mlp(
    input_size: int, hidden_sizes: Sequence[int], output_size: int | None = None
) -> nn.Sequential:
    """FC layers with ReLU after each hidden layer; a linear output layer when ``output_size``."""
    layers: list[nn.Module] = []
    width = input_size
    for size in hidden_sizes:
        layers += [nn.Linear(width, size), nn.ReLU()]
        width = size
    if output_size is not None:
        layers.append(nn.Linear(width, output_size))
    return nn.Sequential(*layers)


def mlp_output_size(input_size: int, hidden_sizes: Sequence[int]) -> int:
    return hidden_sizes[-1] if hidden_sizes else input_size


# torch's fused CPU Adam: the same update rule, 1.4 ms instead of 2.4 ms per DQN update of the
# paper's 128-128-128 net at batch 64 on the 2-core dev machine; deterministic on one machine.
ADAM_OPTIONS: dict[str, Any] = {"fused": True}


def adam(parameters: Any, learning_rate: float) -> th.optim.Adam:
    return th.optim.Adam(parameters, lr=learning_rate, fused=True)


LSTMState = tuple[th.Tensor, th.Tensor]  # (h, c), each (1, batch, hidden)


class RecurrentQNetwork(nn.Module):
    """FC layers, then an LSTM (the paper's last hidden layer), then one Q-value per action."""

    def __init__(
        self,
        observation_size: int,
        hidden_sizes: Sequence[int],
        lstm_hidden_size: int,
        n_actions: int,
    ) -> None:
        super().__init__()
        self.encoder = mlp(observation_size, hidden_sizes)
        self.lstm = nn.LSTM(
            mlp_output_size(observation_size, hidden_sizes), lstm_hidden_size, batch_first=True
        )
        self.head = nn.Linear(lstm_hidden_size, n_actions)
        self.lstm_hidden_size = lstm_hidden_size

    def zero_state(self, batch_size: int = 1) -> LSTMState:
        shape = (1, batch_size, self.lstm_hidden_size)
        return th.zeros(shape), th.zeros(shape)

    def forward(
        self, observations: th.Tensor, state: LSTMState | None = None
    ) -> tuple[th.Tensor, LSTMState]:
        """Q-values (batch, time, actions) for observation sequences (batch, time, obs)."""
        batch, time = observations.shape[:2]
        features = self.encoder(observations.reshape(batch * time, -1)).reshape(batch, time, -1)
        if state is None:
            state = self.zero_state(batch)
        outputs, new_state = self.lstm(features, state)
        return self.head(outputs), new_state

"""RecurrentPPO's policy pieces of ``ppo_lstm``: FC layers in the features extractor (so the
LSTM is the last hidden layer) and a policy that runs the LSTM once per minibatch."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from worker.agents.networks import mlp, mlp_output_size


class FullyConnectedExtractor(BaseFeaturesExtractor):
    """FC layers in front of RecurrentPPO's LSTM, so the LSTM is the last hidden layer."""

    def __init__(self, observation_space: gym.spaces.Box, hidden_sizes: list[int]) -> None:
        input_size = int(np.prod(observation_space.shape))
        super().__init__(observation_space, mlp_output_size(input_size, hidden_sizes))
        self.layers = mlp(input_size, hidden_sizes)

    def forward(self, observations: th.Tensor) -> th.Tensor:
        return self.layers(th.flatten(observations, start_dim=1))


class SequenceStartLstmPolicy(RecurrentActorCriticPolicy):
    """RecurrentPPO's policy with one LSTM call per minibatch instead of one per time step.

    sb3-contrib unrolls the LSTM step by step whenever a minibatch contains an episode start,
    which its rollout buffer always does. Its sequences are cut at episode boundaries, so starts
    only occur at a sequence's first step: zeroing those sequences' initial state and running the
    LSTM once computes the same thing (about 10x faster on the paper's 100-step episodes).
    """

    @staticmethod
    def _process_sequence(
        features: th.Tensor,
        lstm_states: tuple[th.Tensor, th.Tensor],
        episode_starts: th.Tensor,
        lstm: nn.LSTM,
    ) -> tuple[th.Tensor, th.Tensor]:
        n_seq = lstm_states[0].shape[1]
        starts = episode_starts.reshape((n_seq, -1))
        if starts.shape[1] > 1 and th.any(starts[:, 1:] != 0.0):
            return RecurrentActorCriticPolicy._process_sequence(
                features, lstm_states, episode_starts, lstm
            )
        keep = (1.0 - starts[:, 0]).view(1, n_seq, 1)
        sequences = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
        output, new_states = lstm(sequences, (keep * lstm_states[0], keep * lstm_states[1]))
        return th.flatten(output.transpose(0, 1), start_dim=0, end_dim=1), new_states

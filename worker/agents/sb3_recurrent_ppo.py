"""The ``ppo_lstm`` adapter: sb3-contrib's RecurrentPPO (as ``lean_recurrent_ppo.
LeanRecurrentPPO``) with ``recurrent_ppo_policy``'s features extractor and policy."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from sb3_contrib import RecurrentPPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from worker.agents.base import AgentContext
from worker.agents.lean_recurrent_ppo import LeanRecurrentPPO
from worker.agents.recurrent_ppo_policy import FullyConnectedExtractor, SequenceStartLstmPolicy
from worker.agents.sb3_base import DEVICE, SB3Agent
from worker.agents.sb3_ppo import PPO_ADAM_OPTIONS, ppo_options, separate_networks_options


class RecurrentPPOAgent(SB3Agent):
    algorithm = "ppo_lstm"
    model_class: type[RecurrentPPO] = LeanRecurrentPPO
    recurrent = True
    on_policy = True
    shallow_infos = True

    def learner_path(self) -> str:
        # A plain RecurrentPPO (the tests' reference) collects with sb3-contrib's own code.
        rollouts = getattr(self.model, "rollout_path", "sb3-contrib's collect_rollouts")
        return f"rollouts: {rollouts}; train(): sb3-contrib's, eager"

    def build_model(self, context: AgentContext, env: gym.Env | VecEnv) -> BaseAlgorithm:
        hp = context.hyperparameters
        separate: dict[str, Any] = {}
        if hp.separate_networks:
            # Own FC layers and own LSTM for the critic (sb3-contrib's defaults already give
            # the critic its own LSTM: enable_critic_lstm=True, shared_lstm=False).
            separate = {
                **separate_networks_options(hp),
                "shared_lstm": False,
                "enable_critic_lstm": True,
            }
        model_class: Any = self.model_class  # LeanRecurrentPPO (a RecurrentPPO)
        return model_class(
            SequenceStartLstmPolicy,
            env,
            policy_kwargs={
                "features_extractor_class": FullyConnectedExtractor,
                "features_extractor_kwargs": {"hidden_sizes": list(hp.hidden_sizes)},
                "lstm_hidden_size": hp.lstm_hidden_size,
                "n_lstm_layers": 1,
                # The LSTM output feeds the action and value heads directly.
                "net_arch": {"pi": [], "vf": []},
                "activation_fn": nn.ReLU,
                "optimizer_kwargs": PPO_ADAM_OPTIONS,
                **separate,
            },
            seed=context.seed,
            device=DEVICE,
            **ppo_options(hp),
        )

"""The ``ppo`` adapter (SB3's PPO) and the options the PPO family shares."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from worker.agents.base import AgentContext
from worker.agents.networks import ADAM_OPTIONS
from worker.agents.sb3_base import DEVICE, SB3Agent

# SB3's actor-critic policies default to Adam(eps=1e-5); keep that, add the fused kernel.
PPO_ADAM_OPTIONS: dict[str, Any] = {"eps": 1e-5, **ADAM_OPTIONS}


def ppo_options(hp: Any) -> dict[str, Any]:
    return {
        "learning_rate": hp.learning_rate,
        "n_steps": hp.n_steps,
        "batch_size": hp.batch_size,
        "n_epochs": hp.n_epochs,
        "gamma": hp.gamma,
        "gae_lambda": hp.gae_lambda,
        "clip_range": hp.clip_range,
        "ent_coef": hp.ent_coef,
    }


def separate_networks_options(hp: Any) -> dict[str, Any]:
    """Policy options of ``separate_networks``: no features extractor shared by actor and critic
    (RecurrentPPO's FC layers; PPO's extractor only flattens). Absent by default, so the
    default policies are built exactly as before the option existed."""
    return {"share_features_extractor": False} if hp.separate_networks else {}


class PPOAgent(SB3Agent):
    algorithm = "ppo"
    model_class = PPO
    on_policy = True

    def learner_path(self) -> str:
        return "SB3's PPO, eager"

    def build_model(self, context: AgentContext, env: gym.Env | VecEnv) -> BaseAlgorithm:
        hp = context.hyperparameters
        sizes = list(hp.hidden_sizes)
        return PPO(
            "MlpPolicy",
            env,
            policy_kwargs={
                # Separate actor and critic MLPs (SB3's dict net_arch), whatever separate_networks.
                "net_arch": {"pi": sizes, "vf": sizes},
                "activation_fn": nn.ReLU,
                "optimizer_kwargs": PPO_ADAM_OPTIONS,
                **separate_networks_options(hp),
            },
            seed=context.seed,
            device=DEVICE,
            **ppo_options(hp),
        )

"""Agents backed by stable-baselines3 models: ``ddqn``, ``ddqn_per``, ``ppo``, ``ppo_lstm``.

SB3 owns the training loop; a callback forwards every env step to the driver's ``StepHook`` and
stops ``learn`` when the hook says so. Checkpoints are SB3's own zip files.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from worker.agents.base import Agent, AgentContext, StepHook, StepReport
from worker.agents.ddqn import DoubleDQN
from worker.agents.networks import ADAM_OPTIONS, mlp, mlp_output_size
from worker.agents.prioritized_replay import PrioritizedReplayBuffer

DEVICE = "cpu"
# SB3's actor-critic policies default to Adam(eps=1e-5); keep that, add the fused kernel.
PPO_ADAM_OPTIONS: dict[str, Any] = {"eps": 1e-5, **ADAM_OPTIONS}


class _StepHookCallback(BaseCallback):
    """Calls the hook after each env step with the (single) env's action, reward and info."""

    def __init__(self, hook: StepHook) -> None:
        super().__init__(verbose=0)
        self._hook = hook

    def _on_step(self) -> bool:
        action = int(np.asarray(self.locals["actions"]).reshape(-1)[0])
        return self._hook(
            StepReport(
                action=action,
                reward=float(np.asarray(self.locals["rewards"]).reshape(-1)[0]),
                done=bool(np.asarray(self.locals["dones"]).reshape(-1)[0]),
                info=self.locals["infos"][0],
            )
        )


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


class SB3Agent(Agent):
    checkpoint_suffix = ".zip"
    model_class: type[BaseAlgorithm]
    recurrent = False

    def __init__(self, context: AgentContext, model: BaseAlgorithm | None = None) -> None:
        self.context = context
        self.model = model if model is not None else self.build_model(context)

    def build_model(self, context: AgentContext) -> BaseAlgorithm:
        raise NotImplementedError

    def learn(self, total_steps: int, on_step: StepHook) -> None:
        self.model.learn(total_timesteps=total_steps, callback=_StepHookCallback(on_step))

    def predict(self, observation: np.ndarray, state: Any) -> tuple[int, Any]:
        if not self.recurrent:
            action, _ = self.model.predict(observation, deterministic=True)
            return int(np.asarray(action).reshape(-1)[0]), None
        episode_start = np.array([state is None])
        action, new_state = self.model.predict(
            observation, state=state, episode_start=episode_start, deterministic=True
        )
        return int(np.asarray(action).reshape(-1)[0]), new_state

    def action_probabilities(self, observation: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
        """pi(.|s) of the actor-critic policies (PPO, RecurrentPPO); same state as ``predict``."""
        policy: Any = self.model.policy  # ActorCriticPolicy or RecurrentActorCriticPolicy
        policy.set_training_mode(False)
        obs, _ = policy.obs_to_tensor(observation)
        new_state: Any = None
        with th.no_grad():
            if not self.recurrent:
                distribution = policy.get_distribution(obs)
            else:
                episode_start = state is None
                if state is None:  # zero LSTM state at an episode start, as predict() uses
                    zeros = np.zeros(policy.lstm_hidden_state_shape, dtype=np.float32)
                    state = (zeros, zeros)
                lstm_states = (
                    th.as_tensor(state[0], dtype=th.float32),
                    th.as_tensor(state[1], dtype=th.float32),
                )
                starts = th.tensor([float(episode_start)])
                distribution, lstm_states = policy.get_distribution(obs, lstm_states, starts)
                new_state = (lstm_states[0].numpy(), lstm_states[1].numpy())
        probabilities = distribution.distribution.probs.reshape(-1).numpy().astype(np.float64)
        return probabilities, new_state

    def save(self, path: Path) -> None:
        # The replay buffer is not saved: it is not needed to act, and it is large.
        self.model.save(path)

    @classmethod
    def load(cls, path: Path, context: AgentContext) -> Agent:
        model = cls.model_class.load(path, env=None, device=DEVICE)
        return cls(context, model)


class DDQNAgent(SB3Agent):
    algorithm = "ddqn"
    model_class = DoubleDQN

    def replay_options(self, context: AgentContext) -> dict[str, Any]:
        return {}

    def build_model(self, context: AgentContext) -> BaseAlgorithm:
        hp = context.hyperparameters
        return DoubleDQN(
            "MlpPolicy",
            context.env,
            learning_rate=hp.learning_rate,
            buffer_size=hp.buffer_size,
            learning_starts=hp.learning_starts,
            batch_size=hp.batch_size,
            gamma=hp.gamma,
            train_freq=hp.train_freq,
            gradient_steps=hp.gradient_steps,
            target_update_interval=hp.target_update_interval,
            # SB3 measures the epsilon decay as a fraction of the budget given to learn().
            exploration_fraction=1.0,  # replaced in learn() once the budget is known
            exploration_initial_eps=hp.exploration_initial_eps,
            exploration_final_eps=hp.exploration_final_eps,
            policy_kwargs={
                "net_arch": list(hp.hidden_sizes),
                "activation_fn": nn.ReLU,
                "optimizer_kwargs": dict(ADAM_OPTIONS),
            },
            seed=context.seed,
            device=DEVICE,
            **self.replay_options(context),
        )

    def learn(self, total_steps: int, on_step: StepHook) -> None:
        from stable_baselines3.common.utils import LinearSchedule

        model = self.model
        assert isinstance(model, DoubleDQN)
        fraction = min(1.0, self.context.hyperparameters.exploration_steps / total_steps)
        model.exploration_fraction = fraction
        model.exploration_schedule = LinearSchedule(
            model.exploration_initial_eps, model.exploration_final_eps, fraction
        )
        super().learn(total_steps, on_step)


class PrioritizedDDQNAgent(DDQNAgent):
    algorithm = "ddqn_per"

    def replay_options(self, context: AgentContext) -> dict[str, Any]:
        hp = context.hyperparameters
        return {
            "replay_buffer_class": PrioritizedReplayBuffer,
            "replay_buffer_kwargs": {
                "alpha": hp.per_alpha,
                "beta_start": hp.per_beta_start,
                "beta_steps": hp.per_beta_steps,
                "priority_eps": hp.per_eps,
                "seed": context.seed,
            },
        }


def _ppo_options(hp: Any) -> dict[str, Any]:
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


class PPOAgent(SB3Agent):
    algorithm = "ppo"
    model_class = PPO

    def build_model(self, context: AgentContext) -> BaseAlgorithm:
        hp = context.hyperparameters
        sizes = list(hp.hidden_sizes)
        return PPO(
            "MlpPolicy",
            context.env,
            policy_kwargs={
                "net_arch": {"pi": sizes, "vf": sizes},
                "activation_fn": nn.ReLU,
                "optimizer_kwargs": PPO_ADAM_OPTIONS,
            },
            seed=context.seed,
            device=DEVICE,
            **_ppo_options(hp),
        )


class RecurrentPPOAgent(SB3Agent):
    algorithm = "ppo_lstm"
    model_class = RecurrentPPO
    recurrent = True

    def build_model(self, context: AgentContext) -> BaseAlgorithm:
        hp = context.hyperparameters
        return RecurrentPPO(
            SequenceStartLstmPolicy,
            context.env,
            policy_kwargs={
                "features_extractor_class": FullyConnectedExtractor,
                "features_extractor_kwargs": {"hidden_sizes": list(hp.hidden_sizes)},
                "lstm_hidden_size": hp.lstm_hidden_size,
                "n_lstm_layers": 1,
                # The LSTM output feeds the action and value heads directly.
                "net_arch": {"pi": [], "vf": []},
                "activation_fn": nn.ReLU,
                "optimizer_kwargs": PPO_ADAM_OPTIONS,
            },
            seed=context.seed,
            device=DEVICE,
            **_ppo_options(hp),
        )

"""What every agent backed by a stable-baselines3 model shares: ``SB3Agent``.

SB3 owns the training loop; a callback (``sb3_callbacks``) forwards every env step to the
driver's ``StepHook`` and stops ``learn`` when the hook says so. Checkpoints are SB3's own zip
files (plus the observation statistics of ``observation.normalize`` as one more member, which
SB3's loader ignores).

SB3 stores the action its policy chose. On a step the guard forced (``info["guard_forced"]``)
the stored action is replaced by the executed one (``info["a"]``): the DQN family overrides
``_store_transition``; the PPO family's callback rewrites those rollout-buffer entries at the
end of each rollout, with the behaviour log-probability of the executed action recomputed under
the rollout's policy (values and advantages do not depend on the action).

The adapters: ``sb3_ddqn`` (``ddqn``, ``ddqn_per``), ``sb3_ppo`` (``ppo``),
``sb3_recurrent_ppo`` (``ppo_lstm``, with ``lean_recurrent_ppo``'s rollout collection).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from worker.agents.base import Agent, AgentContext, StepHook
from worker.agents.networks import DEVICE
from worker.agents.normalization import ObservationNormalizer, read_from_zip, write_into_zip
from worker.agents.sb3_callbacks import OnPolicyStepHookCallback, StepHookCallback
from worker.agents.sb3_vec_envs import monitored_vec_env, normalized_vec_env


def silent_logger() -> Logger:
    """SB3's logger as it configures itself at ``verbose=0`` (no output formats) but without a
    folder: its own default makes an empty ``SB3-<date>`` directory in the system temp
    directory on every ``learn``, and nothing is ever written there."""
    return Logger(folder=None, output_formats=[])


class SB3Agent(Agent):
    checkpoint_suffix = ".zip"
    model_class: type[BaseAlgorithm]
    recurrent = False
    on_policy = False
    shallow_infos = False  # wrap the env in ShallowInfoDummyVecEnv (same values, less copying)

    def __init__(
        self,
        context: AgentContext,
        model: BaseAlgorithm | None = None,
        normalizer: ObservationNormalizer | None = None,
    ) -> None:
        self.context = context
        self.vec_normalize: VecNormalize | None = None
        if model is not None:
            self.model = model
            self.model.set_logger(silent_logger())
            self.normalizer = normalizer
            return
        env: gym.Env | VecEnv = context.env
        if context.normalize_observations:
            self.vec_normalize = env = normalized_vec_env(
                context.env, context.hyperparameters.gamma, self.shallow_infos
            )
            # The live statistics: VecNormalize updates its obs_rms in place while training.
            self.normalizer = ObservationNormalizer(
                context.observation_size,
                clip=self.vec_normalize.clip_obs,
                epsilon=self.vec_normalize.epsilon,
                rms=self.vec_normalize.obs_rms,  # type: ignore[arg-type]
            )
        elif self.shallow_infos:
            env = monitored_vec_env(context.env, shallow_infos=True)
        self.model = self.build_model(context, env)
        self.model.set_logger(silent_logger())

    def build_model(self, context: AgentContext, env: gym.Env | VecEnv) -> BaseAlgorithm:
        raise NotImplementedError

    def learn(self, total_steps: int, on_step: StepHook) -> None:
        callback = (
            OnPolicyStepHookCallback(on_step) if self.on_policy else StepHookCallback(on_step)
        )
        self.model.learn(total_timesteps=total_steps, callback=callback)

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
        if self.normalizer is not None:
            write_into_zip(path, self.normalizer)

    @classmethod
    def load(cls, path: Path, context: AgentContext) -> Agent:
        model = cls.model_class.load(path, env=None, device=DEVICE)
        return cls(context, model, read_from_zip(path))

"""Agents backed by stable-baselines3 models: ``ddqn``, ``ddqn_per``, ``ppo``, ``ppo_lstm``.

SB3 owns the training loop; a callback forwards every env step to the driver's ``StepHook`` and
stops ``learn`` when the hook says so. Checkpoints are SB3's own zip files (plus the observation
statistics of ``observation.normalize`` as one more member, which SB3's loader ignores).

SB3 stores the action its policy chose. On a step the guard forced (``info["guard_forced"]``)
the stored action is replaced by the executed one (``info["a"]``): the DQN family overrides
``_store_transition``; the PPO family's callback rewrites those rollout-buffer entries at the
end of each rollout, with the behaviour log-probability of the executed action recomputed under
the rollout's policy (values and advantages do not depend on the action).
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
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from torch import nn

from worker.agents.base import Agent, AgentContext, StepHook, StepReport
from worker.agents.ddqn import DoubleDQN
from worker.agents.networks import ADAM_OPTIONS, mlp, mlp_output_size
from worker.agents.normalization import (
    CLIP_OBSERVATION,
    EPSILON,
    ObservationNormalizer,
    read_from_zip,
    write_into_zip,
)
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
        info = self.locals["infos"][0]
        reward = np.asarray(self.locals["rewards"]).reshape(-1)[0]
        if "unscaled_reward" in info:  # at the vec env's float32, as the reward itself
            reward = np.asarray(info["unscaled_reward"], dtype=reward.dtype)
        return self._hook(
            StepReport(
                action=action,
                reward=float(reward),
                done=bool(np.asarray(self.locals["dones"]).reshape(-1)[0]),
                info=info,
            )
        )


class _OnPolicyStepHookCallback(_StepHookCallback):
    """The hook callback of the PPO family; also stores executed actions on guard-forced steps.

    ``_on_step`` runs before SB3 adds the step to the rollout buffer, at position
    ``rollout_buffer.pos``; the positions of guard-forced steps are rewritten once the rollout
    is complete (``correct_guard_forced_steps``).
    """

    def __init__(self, hook: StepHook) -> None:
        super().__init__(hook)
        self.forced: dict[int, int] = {}  # rollout position -> executed action

    def _on_rollout_start(self) -> None:
        self.forced = {}

    def _on_step(self) -> bool:
        info = self.locals["infos"][0]
        if info.get("guard_forced"):
            model = self.model
            assert isinstance(model, OnPolicyAlgorithm)
            self.forced[int(model.rollout_buffer.pos)] = int(info["a"])
        return super()._on_step()

    def _on_rollout_end(self) -> None:
        model = self.model
        assert isinstance(model, OnPolicyAlgorithm)
        correct_guard_forced_steps(model, self.forced)


def correct_guard_forced_steps(model: OnPolicyAlgorithm, executed: dict[int, int]) -> None:
    """Store the ``executed`` actions (rollout position -> action) with their log-probability
    under the policy that collected the rollout (for RecurrentPPO with the LSTM state stored
    with each step), so PPO treats them as if its policy had sampled them."""
    if not executed:
        return
    buffer: Any = model.rollout_buffer
    index = np.asarray(list(executed), dtype=np.int64)
    buffer.actions[index, 0, 0] = np.asarray(list(executed.values()), dtype=np.float32)
    policy: Any = model.policy
    observations = th.as_tensor(buffer.observations[index, 0], device=DEVICE)
    actions = th.as_tensor(buffer.actions[index, 0, 0], device=DEVICE)
    with th.no_grad():
        if isinstance(model, RecurrentPPO):
            # Stored per step: (layers, envs, hidden); each step becomes its own sequence.
            states = tuple(
                th.as_tensor(stored[index, :, 0, :]).swapaxes(0, 1).contiguous()
                for stored in (buffer.hidden_states_pi, buffer.cell_states_pi)
            )
            starts = th.as_tensor(buffer.episode_starts[index, 0], dtype=th.float32)
            distribution, _ = policy.get_distribution(observations, states, starts)
        else:
            distribution = policy.get_distribution(observations)
        log_probs = distribution.log_prob(actions)
    buffer.log_probs[index, 0] = log_probs.cpu().numpy()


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


def normalized_vec_env(env: gym.Env, gamma: float) -> VecNormalize:
    """``env`` as SB3 would wrap it (Monitor, DummyVecEnv), inside VecNormalize(norm_obs)."""
    monitored = Monitor(env)
    return VecNormalize(
        DummyVecEnv([lambda: monitored]),
        norm_obs=True,
        norm_reward=False,
        clip_obs=CLIP_OBSERVATION,
        epsilon=EPSILON,
        gamma=gamma,
    )


class SB3Agent(Agent):
    checkpoint_suffix = ".zip"
    model_class: type[BaseAlgorithm]
    recurrent = False
    on_policy = False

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
            self.normalizer = normalizer
            return
        env: gym.Env | VecNormalize = context.env
        if context.normalize_observations:
            self.vec_normalize = env = normalized_vec_env(
                context.env, context.hyperparameters.gamma
            )
            # The live statistics: VecNormalize updates its obs_rms in place while training.
            self.normalizer = ObservationNormalizer(
                context.observation_size,
                clip=self.vec_normalize.clip_obs,
                epsilon=self.vec_normalize.epsilon,
                rms=self.vec_normalize.obs_rms,  # type: ignore[arg-type]
            )
        self.model = self.build_model(context, env)

    def build_model(self, context: AgentContext, env: gym.Env | VecNormalize) -> BaseAlgorithm:
        raise NotImplementedError

    def learn(self, total_steps: int, on_step: StepHook) -> None:
        callback = (
            _OnPolicyStepHookCallback(on_step) if self.on_policy else _StepHookCallback(on_step)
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


class DDQNAgent(SB3Agent):
    algorithm = "ddqn"
    model_class = DoubleDQN

    def replay_options(self, context: AgentContext) -> dict[str, Any]:
        return {}

    def build_model(self, context: AgentContext, env: gym.Env | VecNormalize) -> BaseAlgorithm:
        hp = context.hyperparameters
        return DoubleDQN(
            "MlpPolicy",
            env,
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


def _separate_networks_options(hp: Any) -> dict[str, Any]:
    """Policy options of ``separate_networks``: no features extractor shared by actor and critic
    (RecurrentPPO's FC layers; PPO's extractor only flattens). Absent by default, so the
    default policies are built exactly as before the option existed."""
    return {"share_features_extractor": False} if hp.separate_networks else {}


class PPOAgent(SB3Agent):
    algorithm = "ppo"
    model_class = PPO
    on_policy = True

    def build_model(self, context: AgentContext, env: gym.Env | VecNormalize) -> BaseAlgorithm:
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
                **_separate_networks_options(hp),
            },
            seed=context.seed,
            device=DEVICE,
            **_ppo_options(hp),
        )


class RecurrentPPOAgent(SB3Agent):
    algorithm = "ppo_lstm"
    model_class = RecurrentPPO
    recurrent = True
    on_policy = True

    def build_model(self, context: AgentContext, env: gym.Env | VecNormalize) -> BaseAlgorithm:
        hp = context.hyperparameters
        separate: dict[str, Any] = {}
        if hp.separate_networks:
            # Own FC layers and own LSTM for the critic (sb3-contrib's defaults already give
            # the critic its own LSTM: enable_critic_lstm=True, shared_lstm=False).
            separate = {
                **_separate_networks_options(hp),
                "shared_lstm": False,
                "enable_critic_lstm": True,
            }
        return RecurrentPPO(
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
            **_ppo_options(hp),
        )

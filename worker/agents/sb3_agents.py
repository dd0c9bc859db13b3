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

from copy import deepcopy
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3 import PPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import CategoricalDistribution
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn
from torch import nn

from worker.agents.base import Agent, AgentContext, StepHook, StepReport
from worker.agents.ddqn import DoubleDQN
from worker.agents.networks import ADAM_OPTIONS, FunctionalMLP, lstm_call, mlp, mlp_output_size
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
        step = self.locals
        action = int(np.asarray(step["actions"]).reshape(-1)[0])
        info = step["infos"][0]
        reward = np.asarray(step["rewards"]).reshape(-1)[0]
        if "unscaled_reward" in info:  # at the vec env's float32, as the reward itself
            reward = np.asarray(info["unscaled_reward"], dtype=reward.dtype)
        return self._hook(
            StepReport(
                action=action,
                reward=float(reward),
                done=bool(np.asarray(step["dones"]).reshape(-1)[0]),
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


def _lstm_step(
    lstm: nn.LSTM,
    features: th.Tensor,
    lstm_states: tuple[th.Tensor, ...],
    episode_starts: th.Tensor,
) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
    """``SequenceStartLstmPolicy._process_sequence`` for one step per sequence (rollouts), with
    the ``torch.lstm`` call ``nn.LSTM.forward`` makes, without the module's checks."""
    n_seq = lstm_states[0].shape[1]
    keep = (1.0 - episode_starts.reshape((n_seq, -1))[:, 0]).view(1, n_seq, 1)
    sequences = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
    output, hidden, cell = lstm_call(
        lstm, sequences, (keep * lstm_states[0], keep * lstm_states[1])
    )
    return th.flatten(output.transpose(0, 1), start_dim=0, end_dim=1), (hidden, cell)


class LeanRolloutForward:
    """The rollout-time forward passes of a ``SequenceStartLstmPolicy`` (``forward`` and
    ``predict_values`` for single steps) as the same torch kernels on the policy's own
    tensors, without module calls, distribution objects or argument validation.

    ``step`` samples the action as ``torch.distributions.Categorical(logits=...).sample()``
    does (``torch.multinomial`` on the softmax of the normalised logits, same generator), so
    actions, values, log-probabilities and LSTM states are bit for bit those of the policy.
    Built per rollout (``for_policy``): ``None`` for configurations it does not cover (no
    critic LSTM, MLP layers after the LSTMs, another features extractor).
    """

    def __init__(self, policy: SequenceStartLstmPolicy) -> None:
        if policy.share_features_extractor:
            extractor = policy.features_extractor
            assert isinstance(extractor, FullyConnectedExtractor)
            self.pi_features = self.vf_features = FunctionalMLP(extractor.layers)
        else:
            pi_extractor, vf_extractor = policy.pi_features_extractor, policy.vf_features_extractor
            assert isinstance(pi_extractor, FullyConnectedExtractor)
            assert isinstance(vf_extractor, FullyConnectedExtractor)
            self.pi_features = FunctionalMLP(pi_extractor.layers)
            self.vf_features = FunctionalMLP(vf_extractor.layers)
        self.share = policy.share_features_extractor
        assert policy.lstm_critic is not None
        self.lstm_actor, self.lstm_critic = policy.lstm_actor, policy.lstm_critic
        action_net, value_net = policy.action_net, policy.value_net
        assert isinstance(action_net, nn.Linear) and isinstance(value_net, nn.Linear)
        self.action_net, self.value_net = action_net, value_net

    @classmethod
    def for_policy(cls, policy: Any) -> LeanRolloutForward | None:
        if not isinstance(policy, SequenceStartLstmPolicy) or policy.training:
            return None
        extractors = (
            [policy.features_extractor]
            if policy.share_features_extractor
            else [policy.pi_features_extractor, policy.vf_features_extractor]
        )
        mlp_extractor = policy.mlp_extractor
        if (
            policy.lstm_critic is None
            or not all(isinstance(e, FullyConnectedExtractor) for e in extractors)
            or not isinstance(policy.action_dist, CategoricalDistribution)
            or not isinstance(policy.action_net, nn.Linear)
            or not isinstance(policy.value_net, nn.Linear)
            or len(list(mlp_extractor.policy_net)) != 0
            or len(list(mlp_extractor.value_net)) != 0
        ):
            return None
        return cls(policy)

    def _features(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        flat = th.flatten(obs.float(), start_dim=1)  # preprocess_obs of a Box, then the extractor
        pi_features = self.pi_features(flat)
        return pi_features, pi_features if self.share else self.vf_features(flat)

    def step(
        self, obs: th.Tensor, lstm_states: RNNStates, episode_starts: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor, RNNStates]:
        """``policy(obs, lstm_states, episode_starts)``: actions, values, log-probs, states."""
        pi_features, vf_features = self._features(obs)
        latent_pi, states_pi = _lstm_step(
            self.lstm_actor, pi_features, lstm_states.pi, episode_starts
        )
        latent_vf, states_vf = _lstm_step(
            self.lstm_critic, vf_features, lstm_states.vf, episode_starts
        )
        values = F.linear(latent_vf, self.value_net.weight, self.value_net.bias)
        logits = F.linear(latent_pi, self.action_net.weight, self.action_net.bias)
        logits = logits - logits.logsumexp(dim=-1, keepdim=True)  # Categorical(logits=...)
        probabilities = F.softmax(logits, dim=-1)
        actions = th.multinomial(probabilities.reshape(-1, logits.shape[-1]), 1, True).T
        actions = actions.reshape(logits.shape[:-1])
        log_probs = logits.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
        return actions, values, log_probs, RNNStates(states_pi, states_vf)

    def values(
        self, obs: Any, lstm_states: tuple[th.Tensor, ...], episode_starts: th.Tensor
    ) -> th.Tensor:
        """``policy.predict_values(obs, lstm_states, episode_starts)``."""
        _, vf_features = self._features(obs)
        latent_vf, _ = _lstm_step(self.lstm_critic, vf_features, lstm_states, episode_starts)
        return F.linear(latent_vf, self.value_net.weight, self.value_net.bias)


def _add_to_rollout_buffer(
    buffer: RecurrentRolloutBuffer,
    obs: np.ndarray,
    action: np.ndarray,
    reward: np.ndarray,
    episode_start: np.ndarray,
    value: th.Tensor,
    log_prob: th.Tensor,
    lstm_states: RNNStates,
) -> None:
    """``RecurrentRolloutBuffer.add`` for a Box observation space, without its intermediate
    copies (the assignments copy): the same values in the same arrays."""
    pos = buffer.pos
    buffer.hidden_states_pi[pos] = lstm_states.pi[0].numpy()
    buffer.cell_states_pi[pos] = lstm_states.pi[1].numpy()
    buffer.hidden_states_vf[pos] = lstm_states.vf[0].numpy()
    buffer.cell_states_vf[pos] = lstm_states.vf[1].numpy()
    if len(log_prob.shape) == 0:
        log_prob = log_prob.reshape(-1, 1)
    buffer.observations[pos] = obs
    buffer.actions[pos] = action.reshape((buffer.n_envs, buffer.action_dim))
    buffer.rewards[pos] = reward
    buffer.episode_starts[pos] = episode_start
    buffer.values[pos] = value.numpy().flatten()
    buffer.log_probs[pos] = log_prob.numpy()
    buffer.pos += 1
    if buffer.pos == buffer.buffer_size:
        buffer.full = True


class LeanRecurrentPPO(RecurrentPPO):
    """sb3-contrib's RecurrentPPO with a leaner rollout collection: the same computation
    (same actions, values, log-probabilities, LSTM states, buffer contents and random draws, so
    the same training, bit for bit: ``tests/agents/test_agents_speedups.py``) with less
    overhead per env step: forward passes under ``torch.inference_mode`` through
    ``LeanRolloutForward`` and a direct rollout-buffer write. Configurations the lean path does
    not cover (gSDE, non-discrete actions, other policies or buffers) run sb3-contrib's own
    ``collect_rollouts``. ``train`` is sb3-contrib's.
    """

    def collect_rollouts(  # type: ignore[override]
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RecurrentRolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        self.policy.set_training_mode(False)
        lean = LeanRolloutForward.for_policy(self.policy)
        if (
            lean is None
            or self.use_sde
            or not isinstance(self.action_space, spaces.Discrete)
            or not isinstance(self.observation_space, spaces.Box)
            or type(rollout_buffer) is not RecurrentRolloutBuffer
        ):
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        # From here on sb3-contrib's collect_rollouts (2.x) for a Discrete action space.
        assert self._last_obs is not None, "No previous observation was provided"
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        lstm_states: Any = deepcopy(self._last_lstm_states)
        actions: Any
        rewards: Any
        while n_steps < n_rollout_steps:
            with th.inference_mode():
                obs_tensor = th.as_tensor(self._last_obs, device=self.device)
                episode_starts = th.tensor(
                    self._last_episode_starts, dtype=th.float32, device=self.device
                )
                actions, values, log_probs, lstm_states = lean.step(
                    obs_tensor, lstm_states, episode_starts
                )
            actions = actions.numpy()
            clipped_actions = actions
            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1
            actions = actions.reshape(-1, 1)
            for idx, done_ in enumerate(dones):
                if (
                    done_
                    and infos[idx].get("terminal_observation") is not None
                    and infos[idx].get("TimeLimit.truncated", False)
                ):
                    terminal_obs = self.policy.obs_to_tensor(infos[idx]["terminal_observation"])[0]
                    with th.inference_mode():
                        terminal_lstm_state = (
                            lstm_states.vf[0][:, idx : idx + 1, :].contiguous(),
                            lstm_states.vf[1][:, idx : idx + 1, :].contiguous(),
                        )
                        episode_starts = th.tensor([False], dtype=th.float32, device=self.device)
                        terminal_value = lean.values(
                            terminal_obs, terminal_lstm_state, episode_starts
                        )[0]
                    rewards[idx] += self.gamma * terminal_value
            _add_to_rollout_buffer(
                rollout_buffer,
                self._last_obs,  # type: ignore[arg-type]
                actions,
                rewards,
                self._last_episode_starts,  # type: ignore[arg-type]
                values,
                log_probs,
                self._last_lstm_states,  # type: ignore[arg-type]
            )
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones
            self._last_lstm_states = lstm_states
        with th.inference_mode():
            episode_starts = th.tensor(dones, dtype=th.float32, device=self.device)
            values = lean.values(
                th.as_tensor(new_obs, device=self.device), lstm_states.vf, episode_starts
            )
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=dones)
        callback.on_rollout_end()
        return True


class ShallowInfoDummyVecEnv(DummyVecEnv):
    """SB3's ``DummyVecEnv`` returning shallow copies of the info dicts instead of deep copies.

    The eMPC env builds a new info dict (with its own arrays) on every step and nothing changes
    the values afterwards, so copying the dicts (VecNormalize replaces their
    ``terminal_observation``) keeps everything the deep copy kept; it was a third of the
    wrapper overhead per step.
    """

    def step_wait(self) -> VecEnvStepReturn:
        infos = self.buf_infos
        for env_idx in range(self.num_envs):
            obs, self.buf_rews[env_idx], terminated, truncated, infos[env_idx] = self.envs[
                env_idx
            ].step(self.actions[env_idx])
            self.buf_dones[env_idx] = terminated or truncated
            infos[env_idx]["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[env_idx]:
                infos[env_idx]["terminal_observation"] = obs
                obs, self.reset_infos[env_idx] = self.envs[env_idx].reset()
            self._save_obs(env_idx, obs)
        return (
            self._obs_from_buf(),
            np.copy(self.buf_rews),
            np.copy(self.buf_dones),
            [dict(info) for info in infos],
        )


def monitored_vec_env(env: gym.Env, shallow_infos: bool = False) -> DummyVecEnv:
    """``env`` as SB3 would wrap it: Monitor, then DummyVecEnv (or ``ShallowInfoDummyVecEnv``)."""
    monitored = Monitor(env)
    vec_class = ShallowInfoDummyVecEnv if shallow_infos else DummyVecEnv
    return vec_class([lambda: monitored])


def normalized_vec_env(env: gym.Env, gamma: float, shallow_infos: bool = False) -> VecNormalize:
    """``env`` as SB3 would wrap it (Monitor, DummyVecEnv), inside VecNormalize(norm_obs)."""
    return VecNormalize(
        monitored_vec_env(env, shallow_infos),
        norm_obs=True,
        norm_reward=False,
        clip_obs=CLIP_OBSERVATION,
        epsilon=EPSILON,
        gamma=gamma,
    )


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

    def build_model(self, context: AgentContext, env: gym.Env | VecEnv) -> BaseAlgorithm:
        hp = context.hyperparameters
        model_class: Any = self.model_class  # DoubleDQN
        return model_class(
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
                **_separate_networks_options(hp),
            },
            seed=context.seed,
            device=DEVICE,
            **_ppo_options(hp),
        )


class RecurrentPPOAgent(SB3Agent):
    algorithm = "ppo_lstm"
    model_class: type[RecurrentPPO] = LeanRecurrentPPO
    recurrent = True
    on_policy = True
    shallow_infos = True

    def build_model(self, context: AgentContext, env: gym.Env | VecEnv) -> BaseAlgorithm:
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
            **_ppo_options(hp),
        )

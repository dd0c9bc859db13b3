"""``LeanRecurrentPPO``: sb3-contrib's RecurrentPPO with a leaner rollout collection (the same
computation bit for bit; ``tests/agents/test_agents_speedups.py``).

It overrides ``RecurrentPPO.collect_rollouts`` of the pinned sb3-contrib version
(``pyproject.toml``); ``tests/agents/test_sb3_contrib_pin.py`` fails when the overridden
method changes upstream.
"""

from __future__ import annotations

from copy import deepcopy
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from sb3_contrib import RecurrentPPO
from sb3_contrib.common.recurrent.buffers import RecurrentRolloutBuffer
from sb3_contrib.common.recurrent.type_aliases import RNNStates
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import CategoricalDistribution
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from worker.agents.networks import FunctionalMLP, lstm_call
from worker.agents.recurrent_ppo_policy import FullyConnectedExtractor, SequenceStartLstmPolicy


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


LEAN_ROLLOUTS = "lean rollouts (LeanRolloutForward under inference_mode)"


class LeanRecurrentPPO(RecurrentPPO):
    """sb3-contrib's RecurrentPPO with a leaner rollout collection: the same computation
    (same actions, values, log-probabilities, LSTM states, buffer contents and random draws, so
    the same training, bit for bit: ``tests/agents/test_agents_speedups.py``) with less
    overhead per env step: forward passes under ``torch.inference_mode`` through
    ``LeanRolloutForward`` and a direct rollout-buffer write. Configurations the lean path does
    not cover (gSDE, non-discrete actions, other policies or buffers) run sb3-contrib's own
    ``collect_rollouts``. ``train`` is sb3-contrib's.
    """

    rollout_path = "not collected"  # which collection the last rollout ran

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "rollout_path"]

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
            # Not silent: the run records it (RecurrentPPOAgent.learner_path).
            self.rollout_path = (
                "sb3-contrib's collect_rollouts (a configuration the lean path does not cover)"
            )
            return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        self.rollout_path = LEAN_ROLLOUTS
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

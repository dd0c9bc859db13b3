"""The vec-env wrappers of the SB3-backed agents: SB3's own (Monitor, DummyVecEnv,
VecNormalize) and ``ShallowInfoDummyVecEnv``."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from worker.agents.normalization import CLIP_OBSERVATION, EPSILON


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

"""TEST-ONLY stand-in for the eMPC env: same spaces, cheap dynamics, no MPC.

A scalar tracking error drifts away while the agent does not trigger and is pulled back by a
trigger; reward = -error^2 * dt - rho_c * a. Agents are unit-tested against it so their tests
do not depend on the solver; the real env is used by the learning-driver tests.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

OBSERVATION_SIZE = 12
DT_S = 0.2


class StandInTriggerEnv(gym.Env):
    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (Gymnasium's convention)

    def __init__(self, episode_steps: int = 20, rho_c: float = 0.01, drift: float = 0.3) -> None:
        self.action_space = gym.spaces.Discrete(2)
        self.observation_space = gym.spaces.Box(
            -np.inf, np.inf, shape=(OBSERVATION_SIZE,), dtype=np.float32
        )
        self.episode_steps = episode_steps
        self.rho_c = rho_c
        self.drift = drift
        self._error = 0.0
        self._step = 0
        self._since_event = 0

    def _observation(self) -> np.ndarray:
        observation = np.zeros(OBSERVATION_SIZE, dtype=np.float32)
        observation[0] = self._step / self.episode_steps
        observation[2] = self._error
        observation[6] = self._step / self.episode_steps
        observation[8] = 0.0  # the plan's predicted lateral position
        return observation

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        self._error = float(self.np_random.normal(0.0, 0.1))
        self._step = 0
        self._since_event = 0
        return self._observation(), {}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        action = int(action)
        if action == 1:
            self._error *= 0.2
            self._since_event = 0
        else:
            self._since_event += 1
        self._error += self.drift * float(self.np_random.uniform(0.5, 1.0))
        self._step += 1
        stage_cost = self._error**2
        reward = -stage_cost * DT_S - self.rho_c * action
        truncated = self._step >= self.episode_steps
        info = {"a": action, "stage_cost": stage_cost, "steps_since_event": self._since_event}
        return self._observation(), float(reward), False, truncated, info

"""What every learned trigger policy offers to the training driver, and the shared env loop.

An ``Agent`` trains itself for a number of env steps, calling a ``StepHook`` after every env step
(the hook reports episodes, runs evaluations and says when to stop), acts greedily for evaluation
through ``predict`` with an explicit recurrent state, and saves/loads one checkpoint file.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np


@dataclass(frozen=True)
class StepReport:
    """One env step as the training driver sees it."""

    action: int
    reward: float
    done: bool  # terminated or truncated: the episode ended with this step
    info: dict[str, Any]


# Returns False when training must stop now.
StepHook = Callable[[StepReport], bool]


@dataclass(frozen=True)
class AgentContext:
    """What every agent is built from."""

    env: gym.Env  # the training env (also gives the spaces)
    hyperparameters: Any  # the algorithm's model from worker.hyperparams
    seed: int
    episode_steps: int  # the env's step limit per episode

    @property
    def observation_size(self) -> int:
        shape = self.env.observation_space.shape
        if shape is None:
            raise ValueError("env.observation_space: needs a shape (a Box)")
        return int(np.prod(shape))

    @property
    def n_actions(self) -> int:
        return int(self.env.action_space.n)  # type: ignore[attr-defined]


class Agent(ABC):
    """A trainable trigger policy."""

    algorithm: str = ""
    checkpoint_suffix: str = ".pt"

    @abstractmethod
    def learn(self, total_steps: int, on_step: StepHook) -> None:
        """Train for ``total_steps`` env steps or until ``on_step`` returns False."""

    @abstractmethod
    def predict(self, observation: np.ndarray, state: Any) -> tuple[int, Any]:
        """Greedy action for ``observation`` and the recurrent state to pass next time."""

    def initial_state(self) -> Any:
        """Recurrent state at an episode start (None for feed-forward agents)."""
        return None

    def action_probabilities(self, observation: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
        """The policy's distribution over actions and the recurrent state to pass next time.

        Only stochastic policies (``worker.hyperparams.STOCHASTIC_POLICY_ALGORITHMS``) have one;
        evaluation samples from it when ``evaluation.action_selection`` resolves to "sample".
        """
        raise NotImplementedError(f"{self.algorithm}: not a stochastic policy; it acts greedily")

    @abstractmethod
    def save(self, path: Path) -> None:
        """Write everything ``load`` needs to act exactly as now into one file."""

    @classmethod
    @abstractmethod
    def load(cls, path: Path, context: AgentContext) -> Agent:
        """Rebuild a saved agent that acts exactly as the one that was saved."""


@dataclass(frozen=True)
class Transition:
    observation: np.ndarray
    action: int
    reward: float
    next_observation: np.ndarray
    terminated: bool  # a true terminal: no bootstrapping (time-limit truncation is not one)
    truncated: bool


class EpisodeDriver:
    """Runs an env for a step budget on behalf of agents that own their training loop."""

    def __init__(self, env: gym.Env, seed: int) -> None:
        self.env = env
        self.seed = seed
        self.steps = 0

    def run(
        self,
        total_steps: int,
        choose_action: Callable[[np.ndarray], int],
        record: Callable[[Transition], None],
        on_step: StepHook,
        on_episode_start: Callable[[np.ndarray], None] | None = None,
    ) -> None:
        observation, _ = self.env.reset(seed=self.seed if self.steps == 0 else None)
        if on_episode_start is not None:
            on_episode_start(observation)
        while self.steps < total_steps:
            action = choose_action(observation)
            next_observation, reward, terminated, truncated, info = self.env.step(action)
            self.steps += 1
            record(
                Transition(
                    observation=np.asarray(observation, dtype=np.float32),
                    action=action,
                    reward=float(reward),
                    next_observation=np.asarray(next_observation, dtype=np.float32),
                    terminated=bool(terminated),
                    truncated=bool(truncated),
                )
            )
            done = bool(terminated or truncated)
            keep_going = on_step(
                StepReport(action=action, reward=float(reward), done=done, info=info)
            )
            if not keep_going:
                return
            if done:
                observation, _ = self.env.reset()
                if on_episode_start is not None:
                    on_episode_start(observation)
            else:
                observation = next_observation


def linear_schedule(start: float, end: float, steps: int, step: int) -> float:
    """Value at ``step`` of a linear ramp from ``start`` to ``end`` over ``steps`` steps."""
    fraction = min(1.0, step / max(1, steps))
    return start + fraction * (end - start)

"""What every learned trigger policy offers to the training driver, and the shared env loop.

An ``Agent`` trains itself for a number of env steps, calling a ``StepHook`` after every env step
(the hook reports episodes, runs evaluations and says when to stop), acts greedily for evaluation
through ``predict`` with an explicit recurrent state, and saves/loads one checkpoint file.

What a learner stores and learns from is what the env executed: on a step the guard forced
(``info["guard_forced"]``) the action is the env's ``info["a"]`` (1), not the one the agent
chose. The env's first-step forced solve keeps the agent's choice (as before the guard existed;
the action has no effect there). The reward learners see is the env's, scaled by
``config.reward_scale`` on the training env; ``StepReport.reward`` is always the unscaled one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from worker.agents.normalization import ObservationNormalizer


@dataclass(frozen=True)
class StepReport:
    """One env step as the training driver sees it."""

    action: int  # the action the agent chose (the env's executed one is info["a"])
    reward: float  # the env's reward, unscaled (config.reward_scale never reaches the reports)
    done: bool  # terminated or truncated: the episode ended with this step
    info: dict[str, Any]


# Returns False when training must stop now.
StepHook = Callable[[StepReport], bool]


@dataclass(frozen=True)
class AgentContext:
    """What every agent is built from."""

    env: gym.Env  # the training env (also gives the spaces)
    hyperparameters: Any  # the algorithm's model from worker.config.algorithms
    seed: int
    episode_steps: int  # the env's step limit per episode
    normalize_observations: bool = False  # observation.normalize: running mean/std

    def observation_normalizer(self) -> ObservationNormalizer | None:
        """A fresh running normaliser when observations are normalised, else None."""
        return ObservationNormalizer(self.observation_size) if self.normalize_observations else None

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
    # Running observation statistics (observation.normalize), saved in the checkpoint.
    normalizer: ObservationNormalizer | None = None

    def prepare_observation(self, observation: np.ndarray) -> np.ndarray:
        """An env observation as ``predict`` takes it: normalised by the frozen statistics."""
        if self.normalizer is None:
            return observation
        return self.normalizer.normalize(observation)

    @abstractmethod
    def learn(self, total_steps: int, on_step: StepHook) -> None:
        """Train for ``total_steps`` env steps or until ``on_step`` returns False."""

    @abstractmethod
    def predict(self, observation: np.ndarray, state: Any) -> tuple[int, Any]:
        """Greedy action for ``observation`` (prepared: ``prepare_observation``) and the
        recurrent state to pass next time."""

    def learner_path(self) -> str:
        """Which implementation the training ran (the lean update, a library's own, ...): the
        run records it (``RunResult.evaluation["learner_path"]``), so no fallback is silent.
        Every path runs eagerly: ``torch.compile`` lost to the lean eager updates in the
        benchmark (``docs/bench/training.md``) and is not used."""
        return "eager"

    def initial_state(self) -> Any:
        """Recurrent state at an episode start (None for feed-forward agents)."""
        return None

    def action_probabilities(self, observation: np.ndarray, state: Any) -> tuple[np.ndarray, Any]:
        """The policy's distribution over actions and the recurrent state to pass next time.

        Only stochastic policies (``worker.config.algorithms.STOCHASTIC_POLICY_ALGORITHMS``) have one;
        evaluation samples from it when ``evaluation.action_selection`` resolves to "sample".
        """
        raise NotImplementedError(f"{self.algorithm}: not a stochastic policy; it acts greedily")

    def training_summary(self) -> dict[str, float]:
        """Numbers of the training itself for the run's evaluation JSON (key ``training``;
        ``imitation``: what its teacher cost); none by default."""
        return {}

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


def executed_action(action: int, info: dict[str, Any]) -> int:
    """The action to learn from: the env's executed one when the guard forced the step."""
    return int(info["a"]) if info.get("guard_forced") else action


class EpisodeDriver:
    """Runs an env for a step budget on behalf of agents that own their training loop.

    With a ``normalizer`` every observation updates it and the agent sees (and stores) the
    normalised observation. Transitions carry the executed action (``executed_action``) and the
    env's reward (scaled on the training env); the hook gets the unscaled reward.
    """

    def __init__(
        self, env: gym.Env, seed: int, normalizer: ObservationNormalizer | None = None
    ) -> None:
        self.env = env
        self.seed = seed
        self.steps = 0
        self.normalizer = normalizer

    def _observe(self, observation: np.ndarray) -> np.ndarray:
        if self.normalizer is None:
            return observation
        self.normalizer.update(observation)
        return self.normalizer.normalize(observation)

    def run(
        self,
        total_steps: int,
        choose_action: Callable[[np.ndarray], int],
        record: Callable[[Transition], None],
        on_step: StepHook,
        on_episode_start: Callable[[np.ndarray], None] | None = None,
    ) -> None:
        observation, _ = self.env.reset(seed=self.seed if self.steps == 0 else None)
        observation = self._observe(observation)
        if on_episode_start is not None:
            on_episode_start(observation)
        while self.steps < total_steps:
            action = choose_action(observation)
            next_observation, reward, terminated, truncated, info = self.env.step(action)
            next_observation = self._observe(next_observation)
            self.steps += 1
            record(
                Transition(
                    observation=np.asarray(observation, dtype=np.float32),
                    action=executed_action(action, info),
                    reward=float(reward),
                    next_observation=np.asarray(next_observation, dtype=np.float32),
                    terminated=bool(terminated),
                    truncated=bool(truncated),
                )
            )
            done = bool(terminated or truncated)
            unscaled = float(info.get("unscaled_reward", reward))
            keep_going = on_step(StepReport(action=action, reward=unscaled, done=done, info=info))
            if not keep_going:
                return
            if done:
                observation, _ = self.env.reset()
                observation = self._observe(observation)
                if on_episode_start is not None:
                    on_episode_start(observation)
            else:
                observation = next_observation


def linear_schedule(start: float, end: float, steps: int, step: int) -> float:
    """Value at ``step`` of a linear ramp from ``start`` to ``end`` over ``steps`` steps."""
    fraction = min(1.0, step / max(1, steps))
    return start + fraction * (end - start)

"""Learned algorithms by ``RunConfig.algorithm`` name: build, load, and wrap as trigger policies."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from worker.agents.base import Agent, AgentContext
from worker.agents.discrete_sac import DiscreteSAC
from worker.agents.imitation import (
    ImitationAgent,
    build_imitation_agent,
    load_imitation_agent,
)
from worker.agents.lstdq import LSTDQ
from worker.agents.recurrent_ddqn import RecurrentDDQN
from worker.agents.sb3_ddqn import DDQNAgent, PrioritizedDDQNAgent
from worker.agents.sb3_ppo import PPOAgent
from worker.agents.sb3_recurrent_ppo import RecurrentPPOAgent


class _AgentKind:
    def __init__(
        self,
        build: Callable[[AgentContext], Agent],
        load: Callable[[Path, AgentContext], Agent],
        checkpoint_suffix: str,
    ) -> None:
        self.build = build
        self.load = load
        self.checkpoint_suffix = checkpoint_suffix


def _kind(cls: type[Agent], **options: Any) -> _AgentKind:
    return _AgentKind(partial(cls, **options), cls.load, cls.checkpoint_suffix)


AGENTS: dict[str, _AgentKind] = {
    "ddqn": _kind(DDQNAgent),
    "ddqn_per": _kind(PrioritizedDDQNAgent),
    "ddqn_lstm": _kind(RecurrentDDQN, prioritized=False),
    "ddqn_lstm_per": _kind(RecurrentDDQN, prioritized=True),
    "ppo": _kind(PPOAgent),
    "ppo_lstm": _kind(RecurrentPPOAgent),
    "sac": _kind(DiscreteSAC),
    "lstdq": _kind(LSTDQ),
    # The MLP student or, with lstm_size, the LSTM one: chosen by the hyperparameters.
    "imitation": _AgentKind(
        build_imitation_agent, load_imitation_agent, ImitationAgent.checkpoint_suffix
    ),
}

LEARNED_ALGORITHMS: tuple[str, ...] = tuple(AGENTS)  # the built-in ones


def register_agent(algorithm: str, cls: type[Agent]) -> None:
    """Make ``cls`` the learned algorithm ``algorithm`` (a trigger-policy plugin's, on its first
    use in a process). A name already registered keeps its class: built-ins are never replaced.
    """
    AGENTS.setdefault(algorithm, _kind(cls))


def _kind_of(algorithm: str) -> _AgentKind:
    try:
        return AGENTS[algorithm]
    except KeyError:
        raise ValueError(
            f"algorithm {algorithm!r} is not a learned algorithm; known: {', '.join(AGENTS)}"
        ) from None


def build_agent(algorithm: str, context: AgentContext) -> Agent:
    return _kind_of(algorithm).build(context)


def load_agent(algorithm: str, path: Path, context: AgentContext) -> Agent:
    return _kind_of(algorithm).load(Path(path), context)


def checkpoint_suffix(algorithm: str) -> str:
    return _kind_of(algorithm).checkpoint_suffix


class LearnedTriggerPolicy:
    """A trained agent as a trigger policy; recurrent state reset per episode.

    Observations go through ``Agent.prepare_observation`` (the frozen normalisation statistics
    of ``observation.normalize``) before the agent sees them.

    ``action_selection``: "greedy" takes the agent's best action; "sample" draws from the
    policy's distribution with this object's own generator, restarted by ``reseed`` at every
    evaluation episode, so the same episode seed gives the same actions (and nothing else in the
    process, e.g. torch's global generator during training, is disturbed).
    """

    def __init__(self, agent: Agent, action_selection: str = "greedy", seed: int = 0) -> None:
        if action_selection not in ("greedy", "sample"):
            raise ValueError(f"action_selection: {action_selection!r} is not greedy or sample")
        self.agent = agent
        self.action_selection = action_selection
        self._rng = np.random.default_rng(seed)
        self._state: Any = agent.initial_state()

    def reseed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        self._state = self.agent.initial_state()

    def act(self, observation: np.ndarray, info: dict[str, Any] | None = None) -> int:
        observation = self.agent.prepare_observation(np.asarray(observation, dtype=np.float32))
        if self.action_selection == "greedy":
            action, self._state = self.agent.predict(observation, self._state)
            return action
        probabilities, self._state = self.agent.action_probabilities(observation, self._state)
        cumulative = np.cumsum(probabilities)
        return int(
            min(
                np.searchsorted(cumulative, self._rng.random() * cumulative[-1], "right"),
                len(cumulative) - 1,
            )
        )

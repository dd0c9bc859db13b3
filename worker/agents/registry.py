"""Learned algorithms by ``RunConfig.algorithm`` name: build, load, and wrap as trigger policies."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from worker.agents.base import Agent, AgentContext
from worker.agents.discrete_sac import DiscreteSAC
from worker.agents.lstdq import LSTDQ
from worker.agents.recurrent_ddqn import RecurrentDDQN
from worker.agents.sb3_agents import DDQNAgent, PPOAgent, PrioritizedDDQNAgent, RecurrentPPOAgent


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
}

LEARNED_ALGORITHMS: tuple[str, ...] = tuple(AGENTS)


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
    """A trained agent as a trigger policy: greedy actions, recurrent state reset per episode."""

    def __init__(self, agent: Agent) -> None:
        self.agent = agent
        self._state: Any = agent.initial_state()

    def reset(self) -> None:
        self._state = self.agent.initial_state()

    def act(self, observation: np.ndarray, info: dict[str, Any] | None = None) -> int:
        action, self._state = self.agent.predict(
            np.asarray(observation, dtype=np.float32), self._state
        )
        return action

"""Evaluate any trigger policy on the event-triggered MPC environment."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from worker.config import RunConfig
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.metrics import mpc_cost, trigger_frequency
from worker.empc.triggers import TriggerPolicy
from worker.sink import TRACE_FIELDS

_INTEGER_FIELDS = {"a", "solver_status", "steps_since_event"}


@dataclass(frozen=True)
class EpisodeEvaluation:
    """One evaluated episode; ``cost = -return_`` as Table I prints it."""

    return_: float
    cost: float
    A_f: float
    E_mpc: float
    mpc_solves: int
    mpc_time_s: float
    solver_failures: int
    length: int
    terminated: bool
    trace: dict[str, np.ndarray]  # keys TRACE_FIELDS, one entry per step


@dataclass(frozen=True)
class EvaluationResult:
    episodes: list[EpisodeEvaluation] = field(default_factory=list)

    def _mean(self, name: str) -> float:
        if not self.episodes:
            raise ValueError("episodes: no episode was evaluated")
        return float(np.mean([getattr(episode, name) for episode in self.episodes]))

    @property
    def return_(self) -> float:
        return self._mean("return_")

    @property
    def cost(self) -> float:
        return self._mean("cost")

    @property
    def A_f(self) -> float:
        return self._mean("A_f")

    @property
    def E_mpc(self) -> float:
        return self._mean("E_mpc")

    @property
    def mpc_solves(self) -> float:
        return self._mean("mpc_solves")

    @property
    def mpc_time_s(self) -> float:
        return self._mean("mpc_time_s")


def run_episode(
    policy: TriggerPolicy,
    env: EventTriggeredMPCEnv,
    *,
    seed: int | None = None,
    randomize_initial_state: bool = False,
) -> EpisodeEvaluation:
    """Roll out one episode of ``policy`` in ``env`` and collect its metrics and trace."""
    options = {"randomize": True} if randomize_initial_state else None
    observation, info = env.reset(seed=seed, options=options)
    reseed = getattr(policy, "reseed", None)
    if seed is not None and callable(reseed):
        reseed(seed)
    policy.reset()
    columns: dict[str, list[float]] = {name: [] for name in TRACE_FIELDS}
    total_reward = 0.0
    terminated = truncated = False
    while not (terminated or truncated):
        action = policy.act(observation, info)
        observation, reward, terminated, truncated, info = env.step(action)
        total_reward += reward
        for name in TRACE_FIELDS:
            columns[name].append(info[name])
    trace = {
        name: np.asarray(values, dtype=np.int64 if name in _INTEGER_FIELDS else np.float64)
        for name, values in columns.items()
    }
    length = len(trace["t"])
    return EpisodeEvaluation(
        return_=total_reward,
        cost=-total_reward,
        A_f=trigger_frequency(trace["a"], length),
        E_mpc=mpc_cost(trace["stage_cost"], env.dt_s),
        mpc_solves=env.mpc_solves,
        mpc_time_s=env.mpc_time_s,
        solver_failures=env.solver_failures,
        length=length,
        terminated=terminated,
        trace=trace,
    )


def evaluate(
    policy: TriggerPolicy,
    config: RunConfig,
    episodes: int = 1,
    *,
    seed: int | None = None,
    randomize_initial_state: bool = False,
    env: EventTriggeredMPCEnv | None = None,
) -> EvaluationResult:
    """Evaluate ``policy`` for ``episodes`` episodes; episode i is seeded with ``seed + i``."""
    if episodes < 1:
        raise ValueError("episodes: must be >= 1")
    env = env if env is not None else EventTriggeredMPCEnv(config)
    results = [
        run_episode(
            policy,
            env,
            seed=None if seed is None else seed + index,
            randomize_initial_state=randomize_initial_state,
        )
        for index in range(episodes)
    ]
    return EvaluationResult(episodes=results)

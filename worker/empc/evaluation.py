"""Evaluate any trigger policy on the event-triggered MPC environment."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from worker.config import RANDOM_EVALUATION_SEED_OFFSET, RunConfig
from worker.config.sink import (
    MODEL_BEST,
    MODEL_FINAL,
    OUTCOMES,
    SET_RANDOM,
    SET_TEST,
    SET_VALIDATION,
    SET_X0,
    TRACE_FIELDS,
    EvaluatedEpisodeRecord,
    episode_outcome,
    summarize_episodes,
)
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.metrics import mpc_cost, trigger_frequency
from worker.empc.triggers import TriggerPolicy

_INTEGER_FIELDS = {"a", "solver_status", "steps_since_event", "forced"}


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
    guard_solves: int = 0  # solves the guard forced (config.guard; trace column "forced")

    @property
    def outcome(self) -> str:
        """ok, off_path (E_mpc > 1 inside the band) or left_band (terminated)."""
        return episode_outcome(self.terminated, self.E_mpc)

    def record(self, model: str, set_name: str, index: int) -> EvaluatedEpisodeRecord:
        return EvaluatedEpisodeRecord(
            model=model,
            set=set_name,
            index=index,
            return_=self.return_,
            cost=self.cost,
            A_f=self.A_f,
            E_mpc=self.E_mpc,
            mpc_solves=self.mpc_solves,
            mpc_time_s=self.mpc_time_s,
            length=self.length,
            outcome=self.outcome,
        )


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

    @property
    def guard_solves(self) -> float:
        return self._mean("guard_solves")


def run_episode(
    policy: TriggerPolicy,
    env: EventTriggeredMPCEnv,
    *,
    seed: int | None = None,
    randomize_initial_state: bool = False,
    initial_state: np.ndarray | None = None,
) -> EpisodeEvaluation:
    """Roll out one episode of ``policy`` in ``env`` and collect its metrics and trace.

    ``seed`` seeds the env's reset and, through ``reseed``, a sampling policy's generator.
    A_f is the number of triggers over the scenario's T_e steps (eq. 15), also for an
    episode that ended early.
    """
    options: dict[str, object] = {}
    if randomize_initial_state:
        options["randomize"] = True
    if initial_state is not None:
        options["initial_state"] = initial_state
    bind_env = getattr(policy, "bind_env", None)
    if callable(bind_env):  # a policy that simulates the env it acts in (lookahead)
        bind_env(env)
    observation, info = env.reset(seed=seed, options=options or None)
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
        A_f=trigger_frequency(trace["a"], env.steps_per_episode),
        E_mpc=mpc_cost(trace["stage_cost"], env.dt_s),
        mpc_solves=env.mpc_solves,
        mpc_time_s=env.mpc_time_s,
        solver_failures=env.solver_failures,
        length=length,
        terminated=terminated,
        trace=trace,
        guard_solves=int(trace["forced"].sum()),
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


# Stream ids of the seeded start sets: the validation and test starts come from different
# streams of the same ``evaluation.starts_seed``, so the sets are disjoint (with probability 1)
# and each is prefix-stable: the first k of N starts are the same for every N >= k.
_SET_STREAMS = {SET_VALIDATION: 1, SET_TEST: 2}


def start_states(config: RunConfig, set_name: str, count: int) -> np.ndarray:
    """(count, 6) initial states of the validation or test set: x0 plus seeded Gaussian noise."""
    if set_name not in _SET_STREAMS:
        raise ValueError(f"set_name: {set_name!r} is not validation or test")
    scenario = config.scenario
    rng = np.random.default_rng([config.evaluation.starts_seed, _SET_STREAMS[set_name]])
    noise = rng.standard_normal((count, len(scenario.initial_state)))
    return np.asarray(scenario.initial_state) + noise * np.asarray(scenario.initial_state_noise)


def episode_seed(config: RunConfig, set_name: str, index: int) -> int:
    """Seed of episode ``index`` of a set: the env reset and a sampling policy's generator."""
    if set_name == SET_X0:
        return config.seed + index
    if set_name == SET_RANDOM:
        return config.seed + RANDOM_EVALUATION_SEED_OFFSET + index
    stream = _SET_STREAMS[set_name]
    return int(np.random.SeedSequence([config.seed, stream, index]).generate_state(1)[0])


def set_size(config: RunConfig, set_name: str) -> int:
    """How many episodes ``config`` evaluates on ``set_name``."""
    return {
        SET_X0: config.eval_episodes,
        SET_RANDOM: config.eval_random_episodes,
        SET_VALIDATION: config.evaluation.validation_starts,
        SET_TEST: config.evaluation.test_starts,
    }[set_name]


def evaluate_set(
    policy: TriggerPolicy,
    config: RunConfig,
    set_name: str,
    env: EventTriggeredMPCEnv,
    count: int | None = None,
) -> list[EpisodeEvaluation]:
    """The episodes of one evaluation set (``count`` defaults to the config's size of it)."""
    return list(iterate_set(policy, config, set_name, env, count))


def iterate_set(
    policy: TriggerPolicy,
    config: RunConfig,
    set_name: str,
    env: EventTriggeredMPCEnv,
    count: int | None = None,
) -> Iterator[EpisodeEvaluation]:
    """The episodes of one evaluation set, one at a time (a caller may stop in between)."""
    count = set_size(config, set_name) if count is None else count
    states = start_states(config, set_name, count) if set_name in _SET_STREAMS else None
    for index in range(count):
        yield run_episode(
            policy,
            env,
            seed=episode_seed(config, set_name, index),
            randomize_initial_state=set_name == SET_RANDOM,
            initial_state=None if states is None else states[index],
        )


def aggregate(episodes: list[EpisodeEvaluation]) -> dict[str, float]:
    """Mean, spread, median and quartiles of the cost, mean A_f, E_mpc, MPC and guard solves,
    outcome counts."""
    costs = np.array([episode.cost for episode in episodes], dtype=float)
    result: dict[str, float] = {"n": float(len(episodes))}
    if len(episodes):
        q25, median, q75 = np.percentile(costs, [25, 50, 75])
        result.update(
            cost=float(costs.mean()),
            cost_std=float(costs.std()),
            cost_median=float(median),
            cost_q25=float(q25),
            cost_q75=float(q75),
            A_f=float(np.mean([e.A_f for e in episodes])),
            E_mpc=float(np.mean([e.E_mpc for e in episodes])),
            mpc_solves=float(np.mean([e.mpc_solves for e in episodes])),
            guard_solves=float(np.mean([e.guard_solves for e in episodes])),
        )
    for outcome in OUTCOMES:
        result[f"outcome_{outcome}"] = float(sum(e.outcome == outcome for e in episodes))
    return result


def scored_sets(config: RunConfig) -> tuple[str, ...]:
    """The sets a run's summary is taken over: the test starts, or else x0 (plus legacy
    randomised episodes), the paper's protocol."""
    if config.evaluation.test_starts:
        return (SET_TEST,)
    return (SET_X0, SET_RANDOM) if config.eval_random_episodes else (SET_X0,)


def evaluated_sets(config: RunConfig) -> tuple[str, ...]:
    """Every non-empty set of the final evaluation, in reporting order."""
    return tuple(
        name
        for name in (SET_X0, SET_RANDOM, SET_VALIDATION, SET_TEST)
        if set_size(config, name) > 0
    )


@dataclass(frozen=True)
class FinalEvaluation:
    """The final evaluation of a run: every set for every model (final, and best if selected)."""

    config: RunConfig
    episodes: dict[str, dict[str, list[EpisodeEvaluation]]]  # model -> set -> episodes
    # Which MPC solve produced the episodes (``NMPC.backend``: compiled or python, and why):
    # the two agree to rounding, but a trained policy can amplify last-digit differences, so
    # runs to be compared should say which one they used.
    mpc_backend: str = ""
    mpc_backend_note: str = ""
    ipopt_backend: str = ""  # ``NMPC.ipopt_backend`` at the end (casadi or compiled)

    def scored(self, model: str = MODEL_FINAL) -> list[EpisodeEvaluation]:
        sets = self.episodes.get(model, {})
        return [episode for name in scored_sets(self.config) for episode in sets.get(name, [])]

    def summary(self) -> dict[str, float]:
        """The run summary (``worker.config.sink.SUMMARY_KEYS`` but ``wall_time_s``)."""
        summary = summarize_episodes(self.scored(MODEL_FINAL))
        validation = self.episodes.get(MODEL_FINAL, {}).get(SET_VALIDATION)
        if validation:
            summary["validation_cost"] = float(np.mean([e.cost for e in validation]))
        best = self.scored(MODEL_BEST)
        if best:
            summary["best_cost"] = float(np.mean([e.cost for e in best]))
            summary["best_A_f"] = float(np.mean([e.A_f for e in best]))
            summary["best_E_mpc"] = float(np.mean([e.E_mpc for e in best]))
        return summary

    def description(self) -> dict[str, Any]:
        """The JSON ``RunResult.evaluation``: settings and per model, per set aggregates."""
        return {
            "action_selection": self.config.action_selection,
            "stale_prediction": self.config.scenario.stale_prediction,
            "guard": self.config.guard.model_dump(mode="json"),
            "summary_sets": list(scored_sets(self.config)),
            "starts_seed": self.config.evaluation.starts_seed,
            "mpc_backend": self.mpc_backend,
            "mpc_backend_note": self.mpc_backend_note,
            "ipopt_backend": self.ipopt_backend,
            "models": {
                model: {name: aggregate(episodes) for name, episodes in sets.items()}
                for model, sets in self.episodes.items()
            },
        }

    def records(self) -> list[EvaluatedEpisodeRecord]:
        return [
            episode.record(model, name, index)
            for model, sets in self.episodes.items()
            for name, episodes in sets.items()
            for index, episode in enumerate(episodes)
        ]

    def first_trace(self) -> dict[str, np.ndarray]:
        """The trace of the final model's first x0 episode (the run page's evaluation plot)."""
        return self.episodes[MODEL_FINAL][SET_X0][0].trace


def run_final_evaluation(
    policies: dict[str, TriggerPolicy], config: RunConfig, env: EventTriggeredMPCEnv
) -> FinalEvaluation:
    """Evaluate each model (``{"final": ..., "best": ...}``) on every set of ``config``."""
    return FinalEvaluation(
        config=config,
        episodes={
            model: {
                name: evaluate_set(policy, config, name, env) for name in evaluated_sets(config)
            }
            for model, policy in policies.items()
        },
        mpc_backend=env.nmpc.backend,
        mpc_backend_note=env.nmpc.backend_note,
        ipopt_backend=env.nmpc.ipopt_backend,
    )

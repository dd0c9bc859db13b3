"""LSTD-Q (Lagoudakis & Parr 2003), the authors' earlier linear trigger policy (``lstdq``).

Features phi(s, a) = [s * 1{a=1}, s * 1{a=0}, one_hot(a)]. After every ``batch_episodes``
episodes of epsilon-greedy play, the weights are re-solved from all samples collected so far:
w = (sum phi (phi - gamma phi')^T + ridge I)^-1 sum phi r, with phi' at the greedy next action
under the previous weights (phi' = 0 after a true terminal). One solve per batch makes the
batches a policy-iteration sequence.

The sums are kept incrementally (``IncrementalLSTDQ``), so a solve costs the same late in a run
as early on: sum phi phi^T and sum phi r gain the new samples' rank-k terms, and sum phi phi'^T
gains the new samples' terms plus a correction for the old samples whose greedy next action
changed with the weights (phi' of a sample only depends on that action). The matrix is the one
``lstdq_solve`` builds from all samples, summed in a different order (equal to float tolerance;
``tests/agents/test_agents_speedups.py`` keeps the batch version as the reference).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from worker.agents.base import (
    Agent,
    AgentContext,
    EpisodeDriver,
    StepHook,
    StepReport,
    Transition,
    linear_schedule,
)
from worker.agents.normalization import load_normalizer


def lstdq_features(observations: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """phi(s, a) for a batch of two-action samples: (batch, 2 * obs + 2)."""
    observations = np.asarray(observations, dtype=np.float64).reshape(len(actions), -1)
    triggered = (np.asarray(actions).reshape(-1, 1) == 1).astype(np.float64)
    return np.hstack(
        [observations * triggered, observations * (1.0 - triggered), 1.0 - triggered, triggered]
    )


def greedy_actions(weights: np.ndarray, observations: np.ndarray) -> np.ndarray:
    count = len(observations)
    q0 = lstdq_features(observations, np.zeros(count, dtype=np.int64)) @ weights
    q1 = lstdq_features(observations, np.ones(count, dtype=np.int64)) @ weights
    return (q1 > q0).astype(np.int64)  # ties: do not trigger


def _solve(a_matrix: np.ndarray, b_vector: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.solve(a_matrix, b_vector)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(a_matrix, b_vector, rcond=None)[0]


def lstdq_solve(
    observations: np.ndarray,
    actions: np.ndarray,
    rewards: np.ndarray,
    next_observations: np.ndarray,
    terminated: np.ndarray,
    previous_weights: np.ndarray,
    gamma: float,
    ridge: float,
) -> np.ndarray:
    """One batch LSTD-Q solve for the greedy policy of ``previous_weights``."""
    phi = lstdq_features(observations, actions)
    next_actions = greedy_actions(previous_weights, next_observations)
    phi_next = (
        lstdq_features(next_observations, next_actions)
        * (1.0 - np.asarray(terminated, dtype=np.float64))[:, None]
    )
    a_matrix = phi.T @ (phi - gamma * phi_next) + ridge * np.eye(phi.shape[1])
    b_vector = phi.T @ np.asarray(rewards, dtype=np.float64)
    return _solve(a_matrix, b_vector)


class IncrementalLSTDQ:
    """The samples of a run and the sums of ``lstdq_solve`` over them, kept up to date.

    Samples go into preallocated arrays (doubled when full). ``solve`` folds the samples added
    since the last solve into sum phi phi^T, sum phi r and sum phi phi'^T (phi' at the greedy
    next action of the previous weights), moves the old samples whose greedy next action
    changed from one phi' to the other, and solves. Its cost grows with the number of new and
    flipped samples; the only full pass is the greedy next action of every stored sample (one
    matrix-vector product).
    """

    def __init__(self, observation_size: int, capacity: int = 1024) -> None:
        self.observation_size = observation_size
        self.size = 2 * observation_size + 2
        self.count = 0  # samples stored
        self.folded = 0  # samples in the sums
        capacity = max(1, capacity)
        self.observations = np.zeros((capacity, observation_size))
        self.next_observations = np.zeros((capacity, observation_size))
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards = np.zeros(capacity)
        self.nonterminal = np.zeros(capacity)
        self.next_actions = np.zeros(capacity, dtype=np.int64)  # of the samples in the sums
        self.phi_phi = np.zeros((self.size, self.size))  # sum phi phi^T
        self.phi_next = np.zeros((self.size, self.size))  # sum phi phi'^T
        self.phi_reward = np.zeros(self.size)  # sum phi r

    def _grow(self) -> None:
        capacity = 2 * len(self.actions)
        for name in (
            "observations",
            "next_observations",
            "actions",
            "rewards",
            "nonterminal",
            "next_actions",
        ):
            old = getattr(self, name)
            new = np.zeros((capacity, *old.shape[1:]), dtype=old.dtype)
            new[: self.count] = old[: self.count]
            setattr(self, name, new)

    def add(
        self,
        observation: np.ndarray,
        action: int,
        reward: float,
        next_observation: np.ndarray,
        terminated: bool,
    ) -> None:
        if self.count == len(self.actions):
            self._grow()
        i = self.count
        # float32 -> float64 as np.array(list of float32 arrays).astype(float64) gives.
        self.observations[i] = np.asarray(observation).reshape(-1)
        self.next_observations[i] = np.asarray(next_observation).reshape(-1)
        self.actions[i] = action
        self.rewards[i] = reward
        self.nonterminal[i] = 1.0 - float(terminated)
        self.count += 1

    def _next_features(self, start: int, stop: int, next_actions: np.ndarray) -> np.ndarray:
        return (
            lstdq_features(self.next_observations[start:stop], next_actions)
            * self.nonterminal[start:stop, None]
        )

    def solve(self, previous_weights: np.ndarray, gamma: float, ridge: float) -> np.ndarray:
        """``lstdq_solve`` over every sample added so far, from the kept sums."""
        old, count = self.folded, self.count
        greedy = greedy_actions(previous_weights, self.next_observations[:count])
        # Old samples whose greedy next action changed: move them from the old phi' to the new.
        flipped = np.flatnonzero(
            (greedy[:old] != self.next_actions[:old]) & (self.nonterminal[:old] != 0.0)
        )
        if len(flipped):
            phi = lstdq_features(self.observations[flipped], self.actions[flipped])
            next_obs = self.next_observations[flipped]
            change = lstdq_features(next_obs, greedy[flipped]) - lstdq_features(
                next_obs, self.next_actions[flipped]
            )
            self.phi_next += phi.T @ change
        if count > old:
            phi = lstdq_features(self.observations[old:count], self.actions[old:count])
            self.phi_phi += phi.T @ phi
            self.phi_next += phi.T @ self._next_features(old, count, greedy[old:count])
            self.phi_reward += phi.T @ self.rewards[old:count]
        self.next_actions[:count] = greedy
        self.folded = count
        a_matrix = self.phi_phi - gamma * self.phi_next + ridge * np.eye(self.size)
        return _solve(a_matrix, self.phi_reward)


class LSTDQ(Agent):
    algorithm = "lstdq"
    checkpoint_suffix = ".npz"

    def __init__(self, context: AgentContext) -> None:
        self.env = context.env
        self.hp = context.hyperparameters
        self.seed = context.seed
        self.rng = np.random.default_rng(self.seed)
        self.weights = np.zeros(2 * context.observation_size + 2)
        self.steps = 0
        self.solves = 0
        self.statistics = IncrementalLSTDQ(context.observation_size)
        self._episodes_since_solve = 0
        self.normalizer = context.observation_normalizer()

    @property
    def _samples(self) -> dict[str, np.ndarray]:
        """The stored samples by field (views), in env-step order."""
        s, n = self.statistics, self.statistics.count
        return {
            "obs": s.observations[:n],
            "action": s.actions[:n],
            "reward": s.rewards[:n],
            "next_obs": s.next_observations[:n],
            "terminated": 1.0 - s.nonterminal[:n],
        }

    def learner_path(self) -> str:
        return "incremental LSTD-Q (IncrementalLSTDQ, numpy)"

    def predict(self, observation: np.ndarray, state: Any) -> tuple[int, Any]:
        return int(greedy_actions(self.weights, np.asarray(observation)[None])[0]), None

    def _choose(self, observation: np.ndarray) -> int:
        eps = linear_schedule(
            self.hp.exploration_initial_eps,
            self.hp.exploration_final_eps,
            self.hp.exploration_steps,
            self.steps,
        )
        if self.rng.random() < eps:
            return int(self.rng.integers(2))
        return self.predict(observation, None)[0]

    def _record(self, transition: Transition) -> None:
        self.statistics.add(
            transition.observation,
            transition.action,
            transition.reward,
            transition.next_observation,
            transition.terminated,
        )
        self.steps += 1

    def solve(self) -> None:
        self.weights = self.statistics.solve(self.weights, self.hp.gamma, self.hp.ridge)
        self.solves += 1

    def learn(self, total_steps: int, on_step: StepHook) -> None:
        def after_step(report: StepReport) -> bool:
            # Solve before the hook sees the episode end, so evaluations use the new weights.
            if report.done:
                self._episodes_since_solve += 1
                if self._episodes_since_solve >= self.hp.batch_episodes:
                    self.solve()
                    self._episodes_since_solve = 0
            return on_step(report)

        EpisodeDriver(self.env, self.seed, self.normalizer).run(
            total_steps, self._choose, self._record, after_step
        )
        if self._episodes_since_solve and self.statistics.count:
            self.solve()

    def save(self, path: Path) -> None:
        arrays: dict[str, np.ndarray] = {"weights": self.weights, "steps": np.array(self.steps)}
        if self.normalizer is not None:
            arrays["observation_normalizer"] = np.array(json.dumps(self.normalizer.state()))
        with open(path, "wb") as handle:
            np.savez(handle, **arrays)  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: Path, context: AgentContext) -> LSTDQ:
        agent = cls(context)
        with np.load(path) as saved:
            agent.weights = saved["weights"].astype(np.float64)
            agent.steps = int(saved["steps"])
            if "observation_normalizer" in saved.files:
                state = json.loads(str(saved["observation_normalizer"]))
                agent.normalizer = load_normalizer(state)
            else:
                agent.normalizer = None
        return agent

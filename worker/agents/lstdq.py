"""LSTD-Q (Lagoudakis & Parr 2003), the authors' earlier linear trigger policy (``lstdq``).

Features phi(s, a) = [s * 1{a=1}, s * 1{a=0}, one_hot(a)]. After every ``batch_episodes``
episodes of epsilon-greedy play, the weights are re-solved from all samples collected so far:
w = (sum phi (phi - gamma phi')^T + ridge I)^-1 sum phi r, with phi' at the greedy next action
under the previous weights (phi' = 0 after a true terminal). One solve per batch makes the
batches a policy-iteration sequence.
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
    try:
        return np.linalg.solve(a_matrix, b_vector)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(a_matrix, b_vector, rcond=None)[0]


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
        self._samples: dict[str, list[Any]] = {
            k: [] for k in ("obs", "action", "reward", "next_obs", "terminated")
        }
        self._episodes_since_solve = 0
        self.normalizer = context.observation_normalizer()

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
        self._samples["obs"].append(transition.observation)
        self._samples["action"].append(transition.action)
        self._samples["reward"].append(transition.reward)
        self._samples["next_obs"].append(transition.next_observation)
        self._samples["terminated"].append(transition.terminated)
        self.steps += 1

    def solve(self) -> None:
        s = self._samples
        self.weights = lstdq_solve(
            np.array(s["obs"]),
            np.array(s["action"]),
            np.array(s["reward"]),
            np.array(s["next_obs"]),
            np.array(s["terminated"], dtype=np.float64),
            self.weights,
            self.hp.gamma,
            self.hp.ridge,
        )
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
        if self._episodes_since_solve and self._samples["obs"]:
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

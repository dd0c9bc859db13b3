"""Trigger policies: decide at each step whether the MPC is re-solved (a = 1) or not (a = 0).

Every policy, baseline or learned, has the same two methods: ``reset()`` at episode start and
``act(observation, info) -> int`` with the observation and info dict of the last ``reset``/``step``
of ``EventTriggeredMPCEnv``. A policy that simulates the env (``lookahead``) also has
``bind_env(env)``, which ``run_episode`` calls before each episode.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from worker.config import RunConfig
from worker.config.algorithms import (
    THRESHOLD_VARIANTS,
    LookaheadHyperparameters,
    PeriodicHyperparameters,
    RandomHyperparameters,
    ThresholdHyperparameters,
)


@runtime_checkable
class TriggerPolicy(Protocol):
    def reset(self) -> None:
        """Called at the start of every episode."""
        ...

    def act(self, observation: np.ndarray, info: dict[str, Any]) -> int:
        """1 to trigger the MPC at this step, 0 to follow the stored plan."""
        ...


class AlwaysTrigger:
    """Time-triggered MPC: solve at every step."""

    def reset(self) -> None:
        pass

    def act(self, observation: np.ndarray, info: dict[str, Any]) -> int:
        return 1


class PeriodicTrigger:
    """Trigger at steps 0, k, 2k, ... of every episode."""

    def __init__(self, period_steps: int) -> None:
        if period_steps < 1:
            raise ValueError("period_steps: must be >= 1")
        self.period_steps = period_steps
        self._step = 0

    def reset(self) -> None:
        self._step = 0

    def act(self, observation: np.ndarray, info: dict[str, Any]) -> int:
        action = int(self._step % self.period_steps == 0)
        self._step += 1
        return action


def _measured_error(info: dict[str, Any]) -> float:
    """The tracking error a rule may act on: the measured state's (with measurement noise the
    env reports it apart; the true error is for scoring only)."""
    return float(info.get("measured_tracking_error", info["tracking_error"]))


class ThresholdTrigger:
    """Trigger when the squared tracking error, or ||x_hat - x_bar||, exceeds ``threshold``.

    ``tracking_error_or_steps`` (a guarded threshold) also triggers once ``max_steps`` steps
    have passed since the last successful solve (``info["steps_since_event"] >= max_steps``),
    so without an error trigger it solves every ``max_steps`` steps.
    """

    def __init__(self, variant: str, threshold: float, max_steps: int | None = None) -> None:
        if variant not in THRESHOLD_VARIANTS:
            raise ValueError(f"variant: {variant!r} is not one of {', '.join(THRESHOLD_VARIANTS)}")
        if not threshold > 0:
            raise ValueError("threshold: must be > 0")
        if variant == "tracking_error_or_steps":
            if max_steps is None or max_steps < 1:
                raise ValueError("max_steps: must be >= 1 with variant tracking_error_or_steps")
        elif max_steps is not None:
            raise ValueError("max_steps: only used by variant tracking_error_or_steps")
        self.variant = variant
        self.threshold = threshold
        self.max_steps = max_steps

    def reset(self) -> None:
        pass

    def act(self, observation: np.ndarray, info: dict[str, Any]) -> int:
        if self.variant == "tracking_error":
            return int(_measured_error(info) ** 2 > self.threshold)
        if self.variant == "tracking_error_or_steps":
            assert self.max_steps is not None
            return int(
                _measured_error(info) ** 2 > self.threshold
                or int(info["steps_since_event"]) >= self.max_steps
            )
        # x_hat and x_bar from the info (whatever the observation kind), at the float32
        # precision of the paper observation, so results match the observation-based rule.
        x_hat, x_bar = info.get("x_hat"), info.get("x_bar")
        if x_hat is None or x_bar is None:  # a bare paper observation
            x_hat, x_bar = observation[:6], observation[6:12]
        deviation = np.asarray(x_hat, dtype=np.float32).astype(float) - np.asarray(
            x_bar, dtype=np.float32
        ).astype(float)
        return int(float(np.linalg.norm(deviation)) > self.threshold)


class RandomTrigger:
    """Trigger with probability ``p`` at every step (seeded; ``reseed`` restarts the stream)."""

    def __init__(self, p: float, seed: int | None = None) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError("p: must be within [0, 1]")
        self.p = p
        self._rng = np.random.default_rng(seed)

    def reseed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self) -> None:
        pass

    def act(self, observation: np.ndarray, info: dict[str, Any]) -> int:
        return int(self._rng.random() < self.p)


def make_baseline_policy(config: RunConfig) -> TriggerPolicy:
    """The baseline trigger policy of ``config.algorithm`` with its hyperparameters."""
    hyperparameters = config.typed_hyperparameters()
    if config.algorithm == "always":
        return AlwaysTrigger()
    if config.algorithm == "periodic":
        assert isinstance(hyperparameters, PeriodicHyperparameters)
        return PeriodicTrigger(hyperparameters.period_steps)
    if config.algorithm == "threshold":
        assert isinstance(hyperparameters, ThresholdHyperparameters)
        return ThresholdTrigger(
            hyperparameters.variant, hyperparameters.threshold, hyperparameters.max_steps
        )
    if config.algorithm == "random":
        assert isinstance(hyperparameters, RandomHyperparameters)
        return RandomTrigger(hyperparameters.trigger_probability, seed=config.seed)
    if config.algorithm == "lookahead":
        assert isinstance(hyperparameters, LookaheadHyperparameters)
        # Imported here: it builds the C rollout, which only a lookahead run needs.
        from worker.empc.lookahead import LookaheadTrigger, lookahead_rule

        return LookaheadTrigger(lookahead_rule(hyperparameters))
    raise ValueError(f"algorithm: {config.algorithm!r} is not a baseline trigger policy")

"""The ``lookahead`` trigger (beyond the paper): a rollout policy over a base rule.

At each step it simulates both choices from the env's current state, solve and skip, each
followed by the base rule (a threshold, a guarded threshold or a period) for
``horizon_steps`` steps or to the episode's end, and takes the cheaper; the cost to go counts
the tracking cost and rho_c per solve (the reward's terms). ``passes`` k > 1 uses the
(k-1)-pass lookahead as the base: rollout of the rollout. The simulation is the C rollout of
``worker.empc.rollout``:

- ``model = "plant"``: the true plant from the true state, the env's own numbers. Clairvoyant:
  a **bound**, not a deployable trigger. With the horizon to the episode's end it is never
  worse than its base rule on the deterministic env (each pass improves on its base: the
  rollout argument; tested).
- ``model = "nominal"``: the MPC's own prediction model from the measured state: deployable,
  at many simulated steps per decision.

The policy reads the env it acts in: ``run_episode`` calls ``bind_env(env)`` before each
episode. Per decision it records the simulated steps and the wall time
(``decision_stats()``, in the run's summary and evaluation JSON).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from worker.empc.rollout import (
    CompiledRule,
    Lookahead,
    Period,
    RolloutEngine,
    Rule,
    Threshold,
    engine_for,
)

if TYPE_CHECKING:
    from worker.config.algorithms import LookaheadHyperparameters
    from worker.empc.env import EventTriggeredMPCEnv


def lookahead_rule(hyperparameters: LookaheadHyperparameters) -> Lookahead:
    """The rollout rule of the ``lookahead`` algorithm's hyperparameters."""
    base: Rule
    if hyperparameters.base_rule == "periodic":
        base = Period(hyperparameters.base_period_steps)
    else:
        base = Threshold(
            hyperparameters.base_variant,
            hyperparameters.base_threshold,
            hyperparameters.base_max_steps,
        )
    return Lookahead(
        base,
        model="nominal" if hyperparameters.model == "nominal" else "plant",
        horizon_steps=hyperparameters.horizon_steps,
        passes=hyperparameters.passes,
    )


class LookaheadTrigger:
    """A trigger policy that decides by simulating both choices (see the module docstring)."""

    def __init__(self, rule: Lookahead) -> None:
        self.rule = rule
        self._env: EventTriggeredMPCEnv | None = None
        self._engine: RolloutEngine | None = None
        self._compiled: CompiledRule | None = None  # the rule and its branch cache, per env
        self.decisions = 0  # decisions taken by simulation (step 0 is forced: not one)
        self.simulated_steps = 0
        self.decision_times_s: list[float] = []
        self.last_costs: tuple[float, float] = (float("nan"), float("nan"))  # (skip, solve)

    def bind_env(self, env: EventTriggeredMPCEnv) -> None:
        """The env the policy acts in (``run_episode`` binds it before each episode)."""
        if self._env is not env:
            self._env = env
            self._engine = engine = engine_for(env.config)
            self._compiled = engine.compile_rule(self.rule)

    def reset(self) -> None:
        self.last_costs = (float("nan"), float("nan"))

    def act(self, observation: np.ndarray, info: dict[str, Any]) -> int:
        env, engine, compiled = self._env, self._engine, self._compiled
        if env is None or engine is None or compiled is None:
            raise RuntimeError("lookahead: call bind_env(env) before acting (run_episode does)")
        started = time.perf_counter()
        state = engine.snapshot(env, measured=self.rule.model == "nominal")
        if state.step_index == 0:
            return 1  # the first solve is forced whatever the policy asks
        decision = engine.decide(state, compiled)
        self.decision_times_s.append(time.perf_counter() - started)
        self.decisions += 1
        self.simulated_steps += decision.simulated_steps
        self.last_costs = (decision.skip_cost, decision.solve_cost)
        return decision.action

    def decision_stats(self) -> dict[str, float]:
        """Decisions, simulated steps and wall time per decision (mean and median, ms)."""
        times = np.asarray(self.decision_times_s, dtype=float)
        n = self.decisions
        return {
            "lookahead_decisions": float(n),
            "lookahead_simulated_steps_per_decision": self.simulated_steps / n if n else 0.0,
            "lookahead_ms_per_decision": float(times.mean() * 1e3) if n else 0.0,
            "lookahead_median_ms_per_decision": float(np.median(times) * 1e3) if n else 0.0,
        }

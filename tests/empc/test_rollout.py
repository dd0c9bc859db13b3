"""The C rollout (worker/empc/rollout.py, sqp_c/rollout.c) against stepping the Python env.

Seeded random cases: a random start, a random prefix of random actions in the env, a snapshot,
then K steps of a random rule (or action sequence) in C and the same K steps in the env. The
costs (-reward) must agree to 1e-12; measured, they are equal bit for bit (the same generated
plant code and the same SQP source, compiled with the same flags), so the test asserts the
tolerance and records the exact equality apart.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from worker.config import RunConfig
from worker.empc import rollout as R
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.triggers import AlwaysTrigger, PeriodicTrigger, ThresholdTrigger, TriggerPolicy

COST_TOLERANCE = 1e-12
CASES_PER_CONFIG = 10

CONFIGS: dict[str, dict[str, Any]] = {
    "default": {"rho_c": 0.01},
    "stale_model": {"rho_c": 0.001, "scenario": {"stale_prediction": "model"}},
    "guard": {"rho_c": 0.01, "guard": {"max_steps_since_event": 4, "max_tracking_error_m": 0.08}},
    # Iteration cap 2: both SQP attempts fail often, so the IPOPT fallback (Python, called
    # back from C) runs, and some of those solves fail as well.
    "fallback": {"rho_c": 0.01, "mpc": {"max_iterations": 2}},
}


class _Actions:
    """A given action sequence as a policy (index from the snapshot on)."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = actions
        self.index = 0

    def reset(self) -> None:
        self.index = 0

    def act(self, observation: np.ndarray, info: dict[str, Any]) -> int:
        action = int(self.actions[self.index])
        self.index += 1
        return action


def _random_rule(rng: np.random.Generator) -> tuple[R.Rule, TriggerPolicy]:
    kind = rng.integers(5)
    if kind == 0:
        return R.Always(), AlwaysTrigger()
    if kind == 1:
        period = int(rng.integers(1, 8))
        return R.Period(period), PeriodicTrigger(period)
    threshold = float(10.0 ** rng.uniform(-4, -1))
    if kind == 2:
        return R.Threshold("tracking_error", threshold), ThresholdTrigger(
            "tracking_error", threshold
        )
    if kind == 3:
        deviation = float(10.0 ** rng.uniform(-2, 0))
        return (
            R.Threshold("state_deviation", deviation),
            ThresholdTrigger("state_deviation", deviation),
        )
    steps = int(rng.integers(2, 7))
    return (
        R.Threshold("tracking_error_or_steps", threshold, steps),
        ThresholdTrigger("tracking_error_or_steps", threshold, steps),
    )


def _env_state(engine: R.RolloutEngine, env: EventTriggeredMPCEnv) -> np.ndarray:
    return np.array(engine.snapshot(env).data)


@pytest.fixture(scope="module", params=sorted(CONFIGS))
def setup(request: pytest.FixtureRequest) -> tuple[str, EventTriggeredMPCEnv, R.RolloutEngine]:
    name = request.param
    env = EventTriggeredMPCEnv(
        RunConfig(algorithm="always"), record_solve_time=False, **CONFIGS[name]
    )
    return name, env, R.engine_for(env.config)


def test_rollout_equals_stepping_the_env(
    setup: tuple[str, EventTriggeredMPCEnv, R.RolloutEngine],
) -> None:
    name, env, engine = setup
    rng = np.random.default_rng(sorted(CONFIGS).index(name) + 34)
    fallbacks_before = engine.fallback_solves
    largest_gap = 0.0
    for case in range(CASES_PER_CONFIG):
        observation, info = env.reset(seed=int(rng.integers(1 << 30)), options={"randomize": True})
        prefix = int(rng.integers(0, 60))
        steps = int(rng.integers(1, env.steps_per_episode - prefix + 5))
        use_actions = case % 3 == 2
        if use_actions:
            actions = (rng.random(steps) < rng.uniform(0.1, 0.7)).astype(int)
            rule: R.Rule | np.ndarray = actions
            policy: TriggerPolicy = _Actions(actions)
        else:
            rule, policy = _random_rule(rng)
        policy.reset()
        for _ in range(prefix):  # a random mid-episode state (the policy sees every step)
            if not use_actions:
                policy.act(observation, info)
            observation, _, terminated, truncated, info = env.step(int(rng.random() < 0.4))
            if terminated or truncated:
                break
        if env._done:
            continue
        before = _env_state(engine, env)
        result = engine.rollout(engine.snapshot(env), rule, steps)
        np.testing.assert_array_equal(_env_state(engine, env), before)  # the env is untouched

        costs, executed = [], []
        for _ in range(steps):
            action = policy.act(observation, info)
            observation, reward, terminated, truncated, info = env.step(action)
            costs.append(-reward)
            executed.append(info["a"])
            if terminated or truncated:
                break
        assert len(result.costs) == len(costs), f"{name} case {case}: episode length differs"
        np.testing.assert_array_equal(result.actions, executed)
        gap = float(np.max(np.abs(result.costs - np.array(costs)))) if costs else 0.0
        largest_gap = max(largest_gap, gap)
        assert gap <= COST_TOLERANCE, f"{name} case {case}: cost gap {gap:.3g}"
        np.testing.assert_allclose(result.final.data, _env_state(engine, env), rtol=0, atol=1e-12)
    # Measured: the C rollout reproduces the env bit for bit on these cases.
    assert largest_gap == 0.0
    if name == "fallback":
        assert engine.fallback_solves > fallbacks_before  # the IPOPT path was exercised


def test_branching_a_snapshot_twice_gives_the_same_rollout(
    reproducible_env: EventTriggeredMPCEnv,
) -> None:
    env = reproducible_env
    env.reset(seed=3, options={"randomize": True})
    for _ in range(7):
        env.step(0)
    start = R.snapshot(env)
    first = R.rollout(start, R.Threshold("tracking_error", 0.0025), 40)
    second = R.rollout(start, R.Threshold("tracking_error", 0.0025), 40)
    np.testing.assert_array_equal(first.costs, second.costs)
    np.testing.assert_array_equal(first.final.data, second.final.data)
    # Continuing from the final snapshot is the same as one longer rollout.
    whole = R.rollout(start, R.Threshold("tracking_error", 0.0025), 60)
    rest = R.rollout(first.final, R.Threshold("tracking_error", 0.0025), 20)
    np.testing.assert_array_equal(whole.costs, np.concatenate([first.costs, rest.costs]))


def test_restore_puts_a_snapshot_back_into_an_env(reproducible_env: EventTriggeredMPCEnv) -> None:
    env = reproducible_env
    env.reset(seed=5, options={"randomize": True})
    for action in (1, 0, 0, 1, 0):
        env.step(action)
    saved = R.snapshot(env)
    later = [-env.step(a)[1] for a in (0, 1, 0, 0)]
    R.restore(env, saved)
    again = [-env.step(a)[1] for a in (0, 1, 0, 0)]
    assert later == again


def test_bad_input_is_refused(reproducible_env: EventTriggeredMPCEnv) -> None:
    env = reproducible_env
    env.reset(seed=0)
    start = R.snapshot(env)
    with pytest.raises(ValueError, match="actions"):
        R.rollout(start, [0, 2, 1], 3)
    with pytest.raises(ValueError, match="model"):
        R.rollout(start, R.Always(), 3, model="oracle")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_steps"):
        R.Threshold("tracking_error", 0.1, 3)
    with pytest.raises(ValueError, match="period_steps"):
        R.Period(0)
    noisy = EventTriggeredMPCEnv(
        RunConfig(algorithm="always"),
        record_solve_time=False,
        scenario={"measurement_noise_std": [0.0, 0.01, 0.01, 0.0, 0.0, 0.0]},
    )
    noisy.reset(seed=0)
    with pytest.raises(ValueError, match="measurement_noise_std"):
        R.snapshot(noisy)


def test_an_error_in_the_ipopt_fallback_is_raised_not_hidden(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    env = EventTriggeredMPCEnv(
        RunConfig(algorithm="always"), record_solve_time=False, **CONFIGS["fallback"]
    )
    engine = R.engine_for(env.config)

    def broken(*args: object, **kwargs: object) -> object:
        raise ValueError("broken IPOPT")

    monkeypatch.setattr(engine._nmpc, "solve", broken)
    with pytest.raises(RuntimeError, match="IPOPT fallback") as raised:
        for seed in range(20):  # always-triggering with 2 iterations meets a failed SQP soon
            env.reset(seed=seed, options={"randomize": True})
            engine.rollout(engine.snapshot(env), R.Always(), env.steps_per_episode)
    assert isinstance(raised.value.__cause__, ValueError)

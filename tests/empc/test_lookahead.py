"""The ``lookahead`` trigger (issue 29): the rollout improvement properties on the deterministic
env, the period-1 base against always-triggering, and the algorithm's registration.

Costs are compared to 1e-12: the rollout argument holds exactly in exact arithmetic; the
episode cost of a policy and the cost-to-go sums a decision compares add the same step costs
in a different grouping, which can differ in the last bits.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from worker.config import RunConfig
from worker.config.sink import MemorySink
from worker.empc import rollout as R
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.evaluation import run_episode, start_states
from worker.empc.lookahead import LookaheadTrigger
from worker.empc.triggers import (
    AlwaysTrigger,
    PeriodicTrigger,
    ThresholdTrigger,
    TriggerPolicy,
    make_baseline_policy,
)
from worker.runner.training import evaluate_baseline

ROUNDING = 1e-12
STARTS = 40  # the pool random starts are drawn from (the validation starts of the config)
BASES: dict[str, tuple[R.Rule, TriggerPolicy]] = {
    "threshold e^2 > 0.0025": (
        R.Threshold("tracking_error", 0.0025),
        ThresholdTrigger("tracking_error", 0.0025),
    ),
    "period 3": (R.Period(3), PeriodicTrigger(3)),
    "guarded threshold 0.01 or 4 steps": (
        R.Threshold("tracking_error_or_steps", 0.01, 4),
        ThresholdTrigger("tracking_error_or_steps", 0.01, 4),
    ),
}


@pytest.fixture(scope="module")
def env() -> EventTriggeredMPCEnv:
    return EventTriggeredMPCEnv(RunConfig(algorithm="always", rho_c=0.01), record_solve_time=False)


@pytest.fixture(scope="module")
def short_env() -> EventTriggeredMPCEnv:
    """30-step episodes: a two-pass lookahead simulates about T^3 steps per episode."""
    return EventTriggeredMPCEnv(
        RunConfig(algorithm="always", rho_c=0.01),
        record_solve_time=False,
        scenario={"episode_duration_s": 6.0},
    )


def _start(env: EventTriggeredMPCEnv, index: int) -> np.ndarray:
    return start_states(env.config, "validation", STARTS)[index]


@settings(max_examples=4, deadline=None, derandomize=True)
@given(index=st.integers(0, STARTS - 1), base=st.sampled_from(sorted(BASES)))
def test_one_pass_is_never_worse_than_its_base_rule(
    env: EventTriggeredMPCEnv, index: int, base: str
) -> None:
    rule, policy = BASES[base]
    start = _start(env, index)
    base_cost = run_episode(policy, env, initial_state=start).cost
    lookahead = LookaheadTrigger(R.Lookahead(rule))
    episode = run_episode(lookahead, env, initial_state=start)
    cost = episode.cost
    assert cost <= base_cost + ROUNDING, f"start {index}, base {base}: {cost} > {base_cost}"
    assert lookahead.decisions == episode.length - 1  # every step but the forced first


@settings(max_examples=3, deadline=None, derandomize=True)
@given(index=st.integers(0, STARTS - 1), base=st.sampled_from(sorted(BASES)))
def test_two_passes_are_never_worse_than_one(
    short_env: EventTriggeredMPCEnv, index: int, base: str
) -> None:
    rule, _ = BASES[base]
    start = _start(short_env, index)
    one = run_episode(LookaheadTrigger(R.Lookahead(rule)), short_env, initial_state=start).cost
    two = run_episode(
        LookaheadTrigger(R.Lookahead(rule, passes=2)), short_env, initial_state=start
    ).cost
    assert two <= one + ROUNDING, f"start {index}, base {base}: two passes {two} > one {one}"


def test_the_plant_model_with_a_period_1_base_reproduces_always_triggering(
    env: EventTriggeredMPCEnv,
) -> None:
    """At every decision of the lookahead's own episode, its "solve" branch (solve, then the
    period-1 base) is always-triggering from that state: its cost to go equals, bit for bit,
    always-triggering's cost to go in the Python env from the same state. (The lookahead itself
    solves less: at rho_c = 0.01 skipping is often cheaper, so its episode is not always's.)"""
    reference = EventTriggeredMPCEnv(env.config, record_solve_time=False)
    engine = R.engine_for(env.config)
    start = _start(env, 0)
    always = run_episode(AlwaysTrigger(), env, initial_state=start)
    lookahead = LookaheadTrigger(R.Lookahead(R.Period(1)))
    lookahead.bind_env(env)
    observation, info = env.reset(options={"initial_state": start})
    checked = 0
    while True:
        action = lookahead.act(observation, info)
        if env._step_index > 0 and env._step_index % 9 == 1:  # every 9th decision
            engine.restore(reference, engine.snapshot(env))
            to_go = 0.0
            done = False
            while not done:
                _, reward, terminated, truncated, _ = reference.step(1)
                to_go += -reward
                done = terminated or truncated
            assert lookahead.last_costs[1] == to_go
            checked += 1
        observation, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert checked >= 10
    episode = run_episode(LookaheadTrigger(R.Lookahead(R.Period(1))), env, initial_state=start)
    assert episode.cost <= always.cost + ROUNDING


def test_nominal_model_runs_and_reports_its_decisions(short_env: EventTriggeredMPCEnv) -> None:
    policy = LookaheadTrigger(R.Lookahead(R.Threshold("tracking_error", 0.0025), model="nominal"))
    episode = run_episode(policy, short_env, initial_state=_start(short_env, 1))
    assert np.isfinite(episode.cost)
    stats = policy.decision_stats()
    assert stats["lookahead_decisions"] == short_env.steps_per_episode - 1
    assert stats["lookahead_simulated_steps_per_decision"] > 1
    assert stats["lookahead_ms_per_decision"] > 0


def test_horizon_limits_the_simulated_steps(short_env: EventTriggeredMPCEnv) -> None:
    policy = LookaheadTrigger(R.Lookahead(R.Period(2), horizon_steps=3))
    run_episode(policy, short_env, initial_state=_start(short_env, 2))
    # Each decision simulates two branches of at most 1 + 3 steps (no branch reuse).
    assert policy.simulated_steps <= 8 * policy.decisions
    assert policy.simulated_steps > 2 * policy.decisions


def test_lookahead_is_a_registered_baseline_with_a_hyperparameter_model() -> None:
    config = RunConfig(
        algorithm="lookahead",
        rho_c=0.01,
        scenario={"episode_duration_s": 4.0},
        hyperparameters={"base_rule": "periodic", "base_period_steps": 2, "passes": 2},
    )
    assert not config.is_learned
    policy = make_baseline_policy(config)
    assert isinstance(policy, LookaheadTrigger)
    assert policy.rule == R.Lookahead(R.Period(2), passes=2)
    defaults = make_baseline_policy(RunConfig(algorithm="lookahead"))
    assert isinstance(defaults, LookaheadTrigger)
    assert defaults.rule == R.Lookahead(R.Threshold("tracking_error", 0.0025))
    with pytest.raises(ValidationError, match="base_max_steps"):
        RunConfig(
            algorithm="lookahead",
            hyperparameters={"base_variant": "tracking_error_or_steps"},
        )
    with pytest.raises(ValidationError, match="model"):
        RunConfig(algorithm="lookahead", hyperparameters={"model": "oracle"})

    result = evaluate_baseline(config, MemorySink())
    assert result.summary["lookahead_decisions"] == 19.0  # 20 steps, the first forced
    assert result.summary["lookahead_simulated_steps_per_decision"] > 0
    assert result.evaluation["decisions"]["lookahead_ms_per_decision"] > 0


@pytest.mark.parametrize("model", ["plant", "nominal"])
def test_the_branch_cache_changes_no_decision(
    short_env: EventTriggeredMPCEnv, model: R.Model
) -> None:
    """Reusing the branch the previous decision chose gives the same decisions and cost-to-go
    values, bit for bit, as simulating both branches afresh (plant: about half the steps)."""
    engine = R.engine_for(short_env.config)
    rule = R.Lookahead(R.Threshold("tracking_error", 0.0025), model=model)
    kept = engine.compile_rule(rule)
    short_env.reset(options={"initial_state": _start(short_env, 3)})
    short_env.step(1)
    reused = fresh = 0
    while not short_env._done:
        state = engine.snapshot(short_env, measured=model == "nominal")
        cached = engine.decide(state, kept)
        afresh = engine.decide(state, rule)
        assert (cached.action, cached.skip_cost, cached.solve_cost) == (
            afresh.action,
            afresh.skip_cost,
            afresh.solve_cost,
        )
        reused += cached.simulated_steps
        fresh += afresh.simulated_steps
        short_env.step(cached.action)
    if model == "plant":
        assert reused < 0.6 * fresh
    else:  # the nominal branches never meet the plant's next state: nothing to reuse
        assert reused == fresh

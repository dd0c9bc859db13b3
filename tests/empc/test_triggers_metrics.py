"""Baseline trigger policies, the metrics on a hand-built trace, and the evaluation results."""

from __future__ import annotations

import numpy as np
import pytest

from worker.config import RunConfig
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.evaluation import evaluate
from worker.empc.metrics import mpc_cost, trigger_frequency
from worker.empc.triggers import (
    AlwaysTrigger,
    PeriodicTrigger,
    RandomTrigger,
    ThresholdTrigger,
    TriggerPolicy,
    make_baseline_policy,
)

NO_OBSERVATION = np.zeros(12, dtype=np.float32)


def test_metrics_on_a_hand_built_trace() -> None:
    actions = [1, 0, 0, 1, 0, 1, 1, 0, 0, 0]  # 4 triggers in 10 steps
    stage_costs = [0.5, 0.25, 0.125, 1.0, 0.0, 0.5, 0.5, 0.25, 0.75, 0.125]  # sum 4.0
    assert trigger_frequency(actions, 10) == pytest.approx(0.4)
    assert mpc_cost(stage_costs, 0.2) == pytest.approx(0.8)
    # The Table I bookkeeping: cost = E_mpc + rho_c * sum(a) (= -return).
    rho_c = 0.01
    rewards = [-c * 0.2 - rho_c * a for c, a in zip(stage_costs, actions, strict=True)]
    assert -sum(rewards) == pytest.approx(0.8 + rho_c * 4)
    with pytest.raises(ValueError, match="steps_per_episode"):
        trigger_frequency(actions, 0)
    with pytest.raises(ValueError, match="dt"):
        mpc_cost(stage_costs, 0.0)


def test_periodic_trigger_pattern_restarts_each_episode() -> None:
    policy = PeriodicTrigger(3)
    policy.reset()
    first = [policy.act(NO_OBSERVATION, {}) for _ in range(7)]
    policy.reset()
    second = [policy.act(NO_OBSERVATION, {}) for _ in range(7)]
    assert first == second == [1, 0, 0, 1, 0, 0, 1]
    with pytest.raises(ValueError, match="period_steps"):
        PeriodicTrigger(0)


def test_threshold_trigger_variants() -> None:
    tracking = ThresholdTrigger("tracking_error", 0.01)
    assert tracking.act(NO_OBSERVATION, {"tracking_error": 0.11}) == 1  # 0.0121 > 0.01
    assert tracking.act(NO_OBSERVATION, {"tracking_error": -0.09}) == 0  # 0.0081
    deviation = ThresholdTrigger("state_deviation", 0.5)
    observation = np.zeros(12, dtype=np.float32)
    observation[2], observation[8] = 1.0, 0.6  # |l_y - l_y_bar| = 0.4
    assert deviation.act(observation, {}) == 0
    observation[3] = 0.4  # norm sqrt(0.16 + 0.16) = 0.566
    assert deviation.act(observation, {}) == 1
    with pytest.raises(ValueError, match="variant"):
        ThresholdTrigger("bogus", 1.0)


def test_random_trigger_is_seeded_and_respects_p() -> None:
    draws = [RandomTrigger(0.3, seed=4) for _ in range(2)]
    sequences = [[policy.act(NO_OBSERVATION, {}) for _ in range(200)] for policy in draws]
    assert sequences[0] == sequences[1]
    assert 0.2 < np.mean(sequences[0]) < 0.4
    assert not any(RandomTrigger(0.0, seed=1).act(NO_OBSERVATION, {}) for _ in range(50))
    assert all(RandomTrigger(1.0, seed=1).act(NO_OBSERVATION, {}) for _ in range(50))


@pytest.mark.parametrize(
    ("algorithm", "hyperparameters", "expected"),
    [
        ("always", {}, AlwaysTrigger),
        ("periodic", {"period_steps": 4}, PeriodicTrigger),
        ("threshold", {"variant": "state_deviation", "threshold": 0.2}, ThresholdTrigger),
        ("random", {"trigger_probability": 0.25}, RandomTrigger),
    ],
)
def test_make_baseline_policy(algorithm: str, hyperparameters: dict, expected: type) -> None:
    policy = make_baseline_policy(RunConfig(algorithm=algorithm, hyperparameters=hyperparameters))
    assert isinstance(policy, expected) and isinstance(policy, TriggerPolicy)
    if algorithm == "threshold":
        assert (policy.variant, policy.threshold) == ("state_deviation", 0.2)  # type: ignore[attr-defined]


def test_make_baseline_policy_rejects_learned_algorithms() -> None:
    with pytest.raises(ValueError, match="algorithm"):
        make_baseline_policy(RunConfig(algorithm="ddqn"))


def test_always_trigger_tracks_the_path_within_table_one_range() -> None:
    config = RunConfig(algorithm="always", rho_c=0.001)
    result = evaluate(AlwaysTrigger(), config, seed=0, env=EventTriggeredMPCEnv(config))
    episode = result.episodes[0]
    assert episode.length == 100 and not episode.terminated and episode.solver_failures == 0
    assert episode.A_f == 1.0 and episode.mpc_solves == 100
    # Table I: E_mpc 0.055-0.058 for (near-)always triggering with P = 50 m.
    assert 0.050 <= episode.E_mpc <= 0.065
    assert episode.cost == pytest.approx(episode.E_mpc + 0.001 * 100)
    assert result.cost == episode.cost and result.A_f == episode.A_f
    # Tracking: after the initial transient the car stays within 0.1 m of the path.
    assert np.max(np.abs(episode.trace["tracking_error"][25:])) < 0.1
    assert episode.trace["l_x"][-1] > 80.0  # it drove forward along the path
    assert episode.mpc_time_s == pytest.approx(float(np.sum(episode.trace["solve_time_s"])))


def test_triggering_less_costs_accuracy_but_saves_solves() -> None:
    config = RunConfig(algorithm="periodic", rho_c=0.0)
    env = EventTriggeredMPCEnv(config)
    always = evaluate(AlwaysTrigger(), config, env=env).episodes[0]
    sparse = evaluate(PeriodicTrigger(5), config, env=env).episodes[0]
    assert sparse.mpc_solves == 20 < always.mpc_solves
    assert sparse.E_mpc > always.E_mpc

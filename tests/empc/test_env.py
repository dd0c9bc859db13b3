"""The event-triggered MPC environment: API checks, plan bookkeeping, reward, episode end."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import worker.empc
from worker.config import RunConfig
from worker.config.sink import TRACE_FIELDS
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.evaluation import evaluate
from worker.empc.triggers import AlwaysTrigger, PeriodicTrigger, RandomTrigger


def test_gymnasium_check_env(reproducible_env: EventTriggeredMPCEnv) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no checker warning either
        gymnasium_check_env(reproducible_env, skip_render_check=True)


def test_stable_baselines3_check_env(reproducible_env: EventTriggeredMPCEnv) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(reproducible_env, warn=True)


def test_check_env_with_steps_since_event_observed() -> None:
    env = EventTriggeredMPCEnv(
        scenario={"observe_steps_since_event": True}, record_solve_time=False
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gymnasium_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)
    env.reset(seed=0)
    for k in (1, 2, 3):
        observation, *_ = env.step(1 if k == 1 else 0)
        assert observation[12] == k


def test_registered_id_builds_the_env_with_overrides() -> None:
    env = gymnasium.make(
        worker.empc.ENV_ID, rho_c=0.05, scenario={"observe_steps_since_event": True}
    )
    observation, info = env.reset(seed=0)
    assert observation.shape == (13,) and observation.dtype == np.float32
    assert env.unwrapped.rho_c == 0.05  # type: ignore[attr-defined]
    assert set(TRACE_FIELDS) <= set(info)
    env.close()


def test_invalid_override_names_the_field() -> None:
    with pytest.raises(ValueError, match="rho_c"):
        EventTriggeredMPCEnv(rho_c=-1.0)


def test_first_step_is_a_forced_trigger_counted_in_the_metrics(
    reproducible_env: EventTriggeredMPCEnv,
) -> None:
    env = reproducible_env
    env.reset(seed=0)
    _, reward, _, _, info = env.step(0)
    assert info["forced_trigger"] and info["requested_action"] == 0
    assert info["a"] == 1 and info["solver_status"] == 1 and info["mpc_solves"] == 1
    assert reward == pytest.approx(-info["stage_cost"] * 0.2 - 0.01 * 1)
    _, reward, _, _, info = env.step(0)
    assert not info["forced_trigger"] and info["a"] == 0 and info["mpc_solves"] == 1
    assert reward == pytest.approx(-info["stage_cost"] * 0.2)


def test_observation_pairs_the_state_with_its_own_prediction(
    reproducible_env: EventTriggeredMPCEnv,
) -> None:
    env = reproducible_env
    env.reset(seed=0)
    observation, _, _, _, info = env.step(1)
    plan_X, plan_U = env._plan_X.copy(), env._plan_U.copy()
    # After the solve at t the state is x_{t+1}; its prediction is X[1], not X[0] (the
    # reference code's off-by-one).
    assert np.allclose(observation[6:], plan_X[1], atol=1e-5)
    assert not np.allclose(plan_X[1], plan_X[0])
    assert np.allclose(observation[:6], info["x_hat"], atol=1e-4)
    # Model mismatch: the measured state drifts from the prediction, but not by much in one step.
    assert 0 < np.linalg.norm(info["x_hat"] - plan_X[1]) < 0.5
    applied = []
    for k in range(2, 9):
        observation, _, _, _, info = env.step(0)
        applied.append((info["T_f"], info["beta_f"]))
        assert info["steps_since_event"] == k
        if k <= 5:
            assert np.allclose(info["x_bar"], plan_X[k])
    # Shifted plan, then the last element held once the plan runs out.
    assert np.allclose(applied[:4], plan_U[1:5])
    assert np.allclose(applied[4:], np.tile(plan_U[4], (3, 1)))
    # Past the horizon x_bar stays at the plan's last prediction (scenario.stale_prediction
    # "freeze", the default; tests/empc/test_evaluation_protocol.py covers "model").
    assert np.allclose(info["x_bar"], plan_X[5])


def test_divergence_terminates_with_penalty() -> None:
    env = EventTriggeredMPCEnv(RunConfig(algorithm="always", rho_c=0.0))
    env.reset(options={"initial_state": [0.0, 10.0, 30.0, 0.0, 0.0, 0.0]})
    _, reward, terminated, truncated, info = env.step(1)
    assert terminated and not truncated and info["terminated_by_divergence"]
    assert reward == pytest.approx(-info["stage_cost"] * 0.2 - 10.0)
    with pytest.raises(RuntimeError):
        env.step(1)


def test_truncation_after_episode_duration(reproducible_env: EventTriggeredMPCEnv) -> None:
    result = evaluate(PeriodicTrigger(2), reproducible_env.config, env=reproducible_env)
    episode = result.episodes[0]
    assert episode.length == 100 and not episode.terminated
    assert episode.trace["t"][-1] == pytest.approx(20.0)
    assert episode.A_f == 0.5 and episode.mpc_solves == 50


def test_reset_options_are_validated(reproducible_env: EventTriggeredMPCEnv) -> None:
    with pytest.raises(ValueError, match="initial_state"):
        reproducible_env.reset(options={"initial_state": [1.0, 2.0]})
    with pytest.raises(ValueError, match="options"):
        reproducible_env.reset(options={"bogus": 1})
    with pytest.raises(ValueError, match="action"):
        reproducible_env.reset()
        reproducible_env.step(2)


def test_randomized_reset_is_seeded(reproducible_env: EventTriggeredMPCEnv) -> None:
    first, _ = reproducible_env.reset(seed=5, options={"randomize": True})
    again, _ = reproducible_env.reset(seed=5, options={"randomize": True})
    other, _ = reproducible_env.reset(seed=6, options={"randomize": True})
    plain, _ = reproducible_env.reset(seed=5)
    assert np.array_equal(first, again) and not np.array_equal(first, other)
    assert np.allclose(plain[:6], [0.0, 10.0, 0.0, -0.0691, 0.2343, -0.0123])


def test_two_seeded_episodes_are_identical(reproducible_env: EventTriggeredMPCEnv) -> None:
    config = reproducible_env.config
    runs = [
        evaluate(
            RandomTrigger(0.4, seed=11),
            config,
            episodes=2,
            seed=3,
            randomize_initial_state=True,
            env=reproducible_env,
        )
        for _ in range(2)
    ]
    for first, second in zip(runs[0].episodes, runs[1].episodes, strict=True):
        assert first.return_ == second.return_ and first.A_f == second.A_f
        for name in TRACE_FIELDS:
            assert np.array_equal(first.trace[name], second.trace[name]), name
    # Different episode seeds give different episodes.
    assert not np.array_equal(runs[0].episodes[0].trace["l_y"], runs[0].episodes[1].trace["l_y"])


def test_injected_solver_failure_falls_back_without_nan() -> None:
    config = RunConfig(algorithm="always", mpc={"max_iterations": 1})
    env = EventTriggeredMPCEnv(config)
    episode = evaluate(AlwaysTrigger(), config, env=env).episodes[0]
    assert episode.solver_failures == episode.mpc_solves == episode.length
    assert np.all(episode.trace["solver_status"] == 2)
    for name in TRACE_FIELDS:
        assert np.all(np.isfinite(episode.trace[name])), name
    assert np.isfinite(episode.return_) and np.isfinite(episode.E_mpc)
    # The fallback is the zero-input plan (no solve ever succeeded): zero inputs applied.
    assert np.all(episode.trace["T_f"] == 0) and np.all(episode.trace["beta_f"] == 0)


def test_failure_mid_episode_keeps_the_previous_plan(
    reproducible_env: EventTriggeredMPCEnv,
) -> None:
    env = reproducible_env
    env.reset(seed=0)
    env.step(1)
    plan_U = env._plan_U.copy()
    original = env.nmpc.mpc
    env.nmpc.mpc = original.model_copy(update={"max_iterations": 1})
    env.nmpc.reset()  # a cold start cannot converge in one iteration
    try:
        _, _, _, _, info = env.step(1)
    finally:
        env.nmpc.mpc = original
    assert info["solver_status"] == 2 and info["solver_failed"] and info["solver_failures"] == 1
    assert info["a"] == 1 and info["steps_since_event"] == 2
    assert (info["T_f"], info["beta_f"]) == pytest.approx(tuple(plan_U[1]))

"""Safe eMPC (the guard), the features observation, training-only settings, config migration."""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from pydantic import ValidationError
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from worker.config import PAPER_INITIAL_STATE, RunConfig, validation_error_location
from worker.config.grids.extended import extended_runs
from worker.config.grids.planning import TABLE_ONE_GUARDED_MAX_STEPS, TABLE_ONE_GUARDED_THRESHOLDS
from worker.config.grids.table_one import table_one_runs
from worker.config.methods import method_label
from worker.config.sink import REQUIRED_SUMMARY_KEYS, TRACE_FIELDS, MemorySink
from worker.empc.env import (
    FEATURE_HEADING_ERROR_RAD,
    FEATURE_NAMES,
    FEATURE_SIZE,
    EventTriggeredMPCEnv,
)
from worker.empc.evaluation import evaluate, run_episode, start_states
from worker.empc.triggers import (
    AlwaysTrigger,
    PeriodicTrigger,
    ThresholdTrigger,
    TriggerPolicy,
    make_baseline_policy,
)
from worker.runner.training import train

NO_OBSERVATION = np.zeros(12, dtype=np.float32)


class NeverTrigger:
    def reset(self) -> None:
        pass

    def act(self, observation: np.ndarray, info: dict[str, Any]) -> int:
        return 0


def _periodic_60(**settings: Any) -> RunConfig:
    return RunConfig(
        algorithm="periodic",
        rho_c=0.01,
        hyperparameters={"period_steps": 60},
        eval_random_episodes=3,
        **settings,
    )


# --- the guard ---------------------------------------------------------------------------


def test_unguarded_period_60_leaves_the_band_and_the_guard_keeps_it_in() -> None:
    unguarded = train(_periodic_60(), MemorySink())
    assert unguarded.summary["outcome_left_band"] == 4  # x0 and the 3 randomised starts
    assert unguarded.summary["guard_solves"] == 0.0

    sink = MemorySink()
    guarded = train(_periodic_60(guard={"max_steps_since_event": 5}), sink)
    assert set(guarded.summary) == set(REQUIRED_SUMMARY_KEYS)
    assert guarded.summary["outcome_left_band"] == 0
    x0 = guarded.evaluation["models"]["final"]["x0"]
    assert x0["outcome_ok"] == 1 and x0["guard_solves"] > 0
    # Periodic 60 solves at steps 0 and 60; every other solve of the episode is the guard's.
    first = sink.evaluations[0]
    assert first.trace is not None
    assert int(first.trace["forced"].sum()) == first.mpc_solves - 2 > 0
    assert first.trace["a"][60] == 1 and first.trace["forced"][60] == 0
    assert guarded.summary["guard_solves"] > 0
    assert guarded.summary["cost"] < unguarded.summary["cost"] / 10

    by_error = train(_periodic_60(guard={"max_tracking_error_m": 0.3}), MemorySink())
    assert by_error.summary["outcome_left_band"] == 0 and by_error.summary["guard_solves"] > 0


def test_guard_forces_on_the_step_bound_counts_the_solve_and_charges_it() -> None:
    rho_c = 0.05
    env = EventTriggeredMPCEnv(
        rho_c=rho_c, guard={"max_steps_since_event": 3}, record_solve_time=False
    )
    episode = run_episode(NeverTrigger(), env)
    trace = episode.trace
    # Step 0 is the first-step forced solve, not a guard solve; then every third step.
    expected = np.zeros(100, dtype=np.int64)
    expected[3::3] = 1
    np.testing.assert_array_equal(trace["forced"], expected)
    np.testing.assert_array_equal(trace["a"], np.maximum(expected, np.eye(1, 100, 0, dtype=int)[0]))
    assert episode.guard_solves == 33 and episode.mpc_solves == 34
    assert episode.A_f == 34 / 100
    assert episode.cost == pytest.approx(episode.E_mpc + rho_c * 34, rel=1e-12)

    env.reset(seed=0)
    _, _, _, _, info = env.step(0)
    assert info["forced_trigger"] and not info["guard_forced"] and info["forced"] == 0
    for _ in range(2):
        _, _, _, _, info = env.step(0)
        assert info["a"] == 0 and not info["guard_forced"]
    _, reward, _, _, info = env.step(0)  # the plan in force is 3 steps old
    assert info["guard_forced"] and info["forced"] == 1 and info["a"] == 1
    assert info["requested_action"] == 0 and not info["forced_trigger"]
    assert reward == pytest.approx(-info["stage_cost"] * 0.2 - rho_c)


def test_guard_forces_on_the_error_bound_at_the_decision_state() -> None:
    bound = 0.2
    env = EventTriggeredMPCEnv(guard={"max_tracking_error_m": bound}, record_solve_time=False)
    _, info = env.reset(seed=0)
    decisions = []
    done = False
    while not done:
        error_at_decision = info["tracking_error"]
        _, _, terminated, truncated, info = env.step(0)
        done = terminated or truncated
        decisions.append((abs(error_at_decision) >= bound, info["guard_forced"], info["t"]))
    assert any(forced for _, forced, _ in decisions)
    for reached, forced, t in decisions[1:]:  # step 0 is the first-step solve
        assert forced == reached, f"t = {t}"


def test_a_requested_solve_is_not_a_guard_solve() -> None:
    env = EventTriggeredMPCEnv(guard={"max_steps_since_event": 1}, record_solve_time=False)
    always = run_episode(AlwaysTrigger(), env)
    assert always.guard_solves == 0 and always.mpc_solves == 100
    never = run_episode(NeverTrigger(), env)
    assert never.guard_solves == 99 and never.mpc_solves == 100  # k = 1 is always-triggering
    np.testing.assert_array_equal(never.trace["l_y"], always.trace["l_y"])


def test_guard_applies_to_the_baselines_of_a_run() -> None:
    config = RunConfig(
        algorithm="threshold",
        hyperparameters={"variant": "tracking_error", "threshold": 100.0},  # never fires itself
        guard={"max_steps_since_event": 4},
    )
    episode = evaluate(make_baseline_policy(config), config).episodes[0]
    assert episode.guard_solves == 24 and episode.mpc_solves == 25


def test_guard_bounds_are_validated() -> None:
    for guard in ({"max_steps_since_event": 0}, {"max_tracking_error_m": 0.0}):
        with pytest.raises(ValueError, match="guard"):
            RunConfig(algorithm="always", guard=guard)
    assert not RunConfig(algorithm="always").guard.enabled


# --- the guarded threshold baseline ------------------------------------------------------


def test_guarded_threshold_triggers_on_either_condition() -> None:
    policy = ThresholdTrigger("tracking_error_or_steps", 0.01, max_steps=3)
    assert policy.act(NO_OBSERVATION, {"tracking_error": 0.11, "steps_since_event": 1}) == 1
    assert policy.act(NO_OBSERVATION, {"tracking_error": 0.05, "steps_since_event": 3}) == 1
    assert policy.act(NO_OBSERVATION, {"tracking_error": 0.05, "steps_since_event": 4}) == 1
    assert policy.act(NO_OBSERVATION, {"tracking_error": -0.09, "steps_since_event": 2}) == 0
    # Without error triggers it is periodic with period max_steps.
    config = RunConfig(
        algorithm="threshold",
        hyperparameters={"variant": "tracking_error_or_steps", "threshold": 1e3, "max_steps": 4},
    )
    guarded = make_baseline_policy(config)
    assert isinstance(guarded, ThresholdTrigger) and guarded.max_steps == 4
    periodic = evaluate(PeriodicTrigger(4), config).episodes[0]
    by_steps = evaluate(guarded, config).episodes[0]
    np.testing.assert_array_equal(by_steps.trace["a"], periodic.trace["a"])
    # With a small threshold the error triggers too: more solves than the period alone.
    config = config.model_copy(
        update={"hyperparameters": {**config.hyperparameters, "threshold": 0.0025}}
    )
    assert evaluate(make_baseline_policy(config), config).episodes[0].mpc_solves > 25


def test_guarded_threshold_hyperparameters_are_validated() -> None:
    with pytest.raises(ValidationError) as raised:
        RunConfig.model_validate(
            {"algorithm": "threshold", "hyperparameters": {"variant": "tracking_error_or_steps"}}
        )
    where, message = validation_error_location(raised.value)
    assert where == "hyperparameters.max_steps" and message.startswith("required with variant")
    with pytest.raises(ValidationError) as raised:
        RunConfig(algorithm="threshold", hyperparameters={"max_steps": 3})
    assert validation_error_location(raised.value) == (
        "hyperparameters.max_steps",
        "only used by variant tracking_error_or_steps",
    )
    with pytest.raises(ValueError, match="max_steps"):
        ThresholdTrigger("tracking_error_or_steps", 0.01)
    with pytest.raises(ValueError, match="max_steps"):
        ThresholdTrigger("tracking_error", 0.01, max_steps=3)


def test_table_one_calibrates_the_guarded_threshold_per_rho() -> None:
    planned = [
        p
        for p in table_one_runs("paper", 1)
        if p.config.hyperparameters.get("variant") == "tracking_error_or_steps"
    ]
    settings = {
        (
            p.config.rho_c,
            p.config.hyperparameters["threshold"],
            p.config.hyperparameters["max_steps"],
        )
        for p in planned
    }
    assert (
        len(planned)
        == len(settings)
        == 3 * len(TABLE_ONE_GUARDED_THRESHOLDS) * len(TABLE_ONE_GUARDED_MAX_STEPS)
    )
    assert all("threshold-calibration" in p.tags for p in planned)
    assert "threshold[tracking_error_or_steps=0.0025,k4,v20t50] rho_c=0.01 seed=0" in {
        p.name for p in planned
    }


# --- the features observation ------------------------------------------------------------


def _episode_observations(env: EventTriggeredMPCEnv, policy: TriggerPolicy, **reset: Any) -> Any:
    observation, info = env.reset(**reset)
    policy.reset()
    observations = [observation]
    done = False
    while not done:
        observation, _, terminated, truncated, info = env.step(policy.act(observation, info))
        observations.append(observation)
        done = terminated or truncated
    return np.array(observations)


@pytest.mark.parametrize("policy", [AlwaysTrigger(), PeriodicTrigger(5)], ids=["always", "k5"])
def test_features_are_finite_and_within_ten(policy: TriggerPolicy) -> None:
    config = RunConfig(
        algorithm="always", observation={"kind": "features"}, evaluation={"test_starts": 10}
    )
    env = EventTriggeredMPCEnv(config, record_solve_time=False)
    episodes = [_episode_observations(env, policy, seed=0)]
    for start in start_states(config, "test", 10):
        episodes.append(_episode_observations(env, policy, options={"initial_state": start}))
    observations = np.concatenate(episodes)
    assert observations.shape[1] == FEATURE_SIZE == len(FEATURE_NAMES) == 11
    assert observations.dtype == np.float32 and np.all(np.isfinite(observations))
    assert np.abs(observations).max() <= 10.0
    assert np.abs(observations).max() > 1.0  # scaled to O(1), not squashed


def test_features_at_the_start_and_along_a_plan() -> None:
    env = EventTriggeredMPCEnv(observation={"kind": "features"}, record_solve_time=False)
    observation, _ = env.reset(seed=0)
    x0 = PAPER_INITIAL_STATE
    path_heading = math.atan(4.0 * 2.0 * math.pi / 50.0)
    features = dict(zip(FEATURE_NAMES, observation.tolist(), strict=True))
    assert features["sin_phase"] == 0.0 and features["cos_phase"] == 1.0
    assert features["lateral_error"] == 0.0
    assert features["heading_error"] == pytest.approx(
        (x0[4] - path_heading) / FEATURE_HEADING_ERROR_RAD
    )
    assert features["v_x"] == pytest.approx(1.0)
    assert features["plan_lateral_deviation"] == features["plan_heading_deviation"] == 0.0
    assert (features["steps_since_event"], features["plan_steps_left"]) == (0.0, 1.0)
    env.step(1)
    for k in range(2, 9):
        observation, _, _, _, info = env.step(0)
        features = dict(zip(FEATURE_NAMES, observation.tolist(), strict=True))
        assert features["steps_since_event"] == pytest.approx(k / 5)
        assert features["plan_steps_left"] == pytest.approx(max(0, 5 - k) / 5)
        assert features["lateral_error"] == pytest.approx(info["tracking_error"], rel=1e-6)


@pytest.mark.parametrize(
    "observation",
    [{"kind": "features"}, {"kind": "features", "normalize": True}, {"steps_since_event": True}],
)
def test_check_env_passes_for_every_observation_kind(observation: dict[str, Any]) -> None:
    env = EventTriggeredMPCEnv(observation=observation, record_solve_time=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gymnasium_check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True)


def test_features_exclude_the_steps_since_event_flag() -> None:
    with pytest.raises(ValueError, match=r"observation\.steps_since_event"):
        RunConfig(algorithm="ddqn", observation={"kind": "features", "steps_since_event": True})


# --- training-only settings ----------------------------------------------------------------


def test_training_env_scales_rewards_and_randomises_starts_evaluation_never() -> None:
    config = RunConfig(
        algorithm="ddqn",
        reward_scale=8.0,
        scenario={"train_initial_state_noise": (0.0, 0.5, 0.5, 0.05, 0.05, 0.02)},
    )
    training = EventTriggeredMPCEnv(config, training=True, record_solve_time=False)
    evaluation = EventTriggeredMPCEnv(config, record_solve_time=False)
    _, first = training.reset(seed=3)
    _, again = training.reset(seed=3)
    _, other = training.reset(seed=4)
    assert np.array_equal(first["x_hat"], again["x_hat"])  # seeded
    assert not np.array_equal(first["x_hat"], other["x_hat"])
    assert not np.array_equal(first["x_hat"], PAPER_INITIAL_STATE)
    _, plain = evaluation.reset(seed=3)
    np.testing.assert_array_equal(plain["x_hat"], PAPER_INITIAL_STATE)
    _, chosen = training.reset(seed=3, options={"initial_state": list(PAPER_INITIAL_STATE)})
    np.testing.assert_array_equal(chosen["x_hat"], PAPER_INITIAL_STATE)  # explicit starts win

    evaluation.reset(seed=0)
    for _ in range(5):
        _, scaled, *_, info = training.step(0)
        _, reward, *_, plain_info = evaluation.step(0)
        assert scaled == 8.0 * info["unscaled_reward"] == 8.0 * reward
        assert "unscaled_reward" not in plain_info
    # Without a scale and noise the training env is the evaluation env.
    training = EventTriggeredMPCEnv(RunConfig(algorithm="ddqn"), training=True)
    _, info = training.reset(seed=3)
    np.testing.assert_array_equal(info["x_hat"], PAPER_INITIAL_STATE)
    *_, info = training.step(0)
    assert "unscaled_reward" not in info


def test_reward_scale_never_changes_a_reported_cost() -> None:
    """Baselines: nothing changes (learners: tests/agents/test_agents_guard_normalization.py)."""
    timed = {"wall_time_s", "mpc_time_s"}
    summaries = [
        {k: v for k, v in train(config, MemorySink()).summary.items() if k not in timed}
        for config in (
            RunConfig(algorithm="periodic", hyperparameters={"period_steps": 3}),
            RunConfig(algorithm="periodic", hyperparameters={"period_steps": 3}, reward_scale=25),
        )
    ]
    assert summaries[0] == summaries[1]


def test_train_noise_is_validated() -> None:
    with pytest.raises(ValueError, match="train_initial_state_noise"):
        RunConfig(algorithm="ddqn", scenario={"train_initial_state_noise": (0, -1, 0, 0, 0, 0)})
    with pytest.raises(ValueError, match="reward_scale"):
        RunConfig(algorithm="ddqn", reward_scale=0.0)


# --- stored configs and method labels ------------------------------------------------------


def test_stored_config_with_the_scenario_flag_migrates_to_observation() -> None:
    stored = RunConfig(algorithm="ddqn").model_dump(mode="json")
    del stored["observation"], stored["guard"], stored["reward_scale"]
    del stored["scenario"]["train_initial_state_noise"]
    stored["scenario"]["observe_steps_since_event"] = True
    config = RunConfig.model_validate(stored)
    assert config.observation.steps_since_event is True
    assert "observe_steps_since_event" not in config.scenario.model_dump()
    dumped = config.model_dump(mode="json")
    assert RunConfig.model_validate(dumped) == config
    assert method_label("ddqn", stored) == method_label("ddqn", dumped) == "ddqn[k-obs]"

    stored["scenario"]["observe_steps_since_event"] = False
    assert RunConfig.model_validate(stored) == RunConfig(algorithm="ddqn")
    assert method_label("ddqn", stored) == "ddqn"
    # A true flag beside an observation section (env overrides merge into a dumped config).
    merged = {**dumped, "scenario": {**dumped["scenario"], "observe_steps_since_event": True}}
    merged["observation"] = {"kind": "paper", "steps_since_event": False, "normalize": True}
    config = RunConfig.model_validate(merged)
    assert config.observation.steps_since_event and config.observation.normalize
    env = EventTriggeredMPCEnv(scenario={"observe_steps_since_event": True})
    assert env.observation_space.shape == (13,)


def test_method_labels_mark_only_non_default_new_settings() -> None:
    def label(**settings: Any) -> str:
        config = RunConfig(algorithm="ppo", **settings)
        return method_label("ppo", config.model_dump(mode="json"))

    assert label() == "ppo"
    assert label(observation={"steps_since_event": True}) == "ppo[k-obs]"
    assert label(observation={"kind": "features", "normalize": True}) == "ppo[features,norm]"
    assert label(guard={"max_steps_since_event": 4}) == "ppo[guard=k4]"
    assert label(guard={"max_tracking_error_m": 0.05}) == "ppo[guard=e0.05]"
    assert (
        label(guard={"max_steps_since_event": 4, "max_tracking_error_m": 0.05})
        == "ppo[guard=k4+e0.05]"
    )
    assert label(reward_scale=10.0) == "ppo[rs=10]"
    assert label(hyperparameters={"separate_networks": True}) == "ppo[sep]"
    noise = RunConfig(algorithm="ppo").scenario.initial_state_noise
    assert label(scenario={"train_initial_state_noise": noise}) == "ppo[train-noise]"
    assert (
        label(scenario={"train_initial_state_noise": (0, 1, 0.5, 0, 0, 0)})
        == "ppo[train-noise=0/1/0.5/0/0/0]"
    )


def test_planned_names_of_existing_cells_are_unchanged() -> None:
    table_one = {p.name for p in table_one_runs("paper", 5)}
    assert {
        "threshold[tracking_error=0.0025,v20t50] rho_c=0 seed=0",
        "threshold[state_deviation=0.1,v20t50] rho_c=0.01 seed=0",
        "periodic[k1,v20t50] rho_c=0 seed=0",
        "always[v20t50] rho_c=0.001 seed=0",
        "lstdq[v20t50] rho_c=0.01 seed=4",
    } <= table_one
    extended = {p.name for p in extended_runs("paper", 3)}
    assert {
        "lstdq[k-obs,rand20] rho_c=0 seed=0",
        "lstdq[rand20] rho_c=0 seed=0",
        "periodic[k2,rand20] rho_c=0 seed=0",
    } <= extended


def test_trace_has_the_forced_column() -> None:
    assert TRACE_FIELDS[-1] == "forced"
    assert "guard_solves" in REQUIRED_SUMMARY_KEYS

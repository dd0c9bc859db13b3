"""The ``imitation`` learner (issue 29): DAgger imitation of a teacher on the real eMPC env.

- Imitating a periodic-3 teacher, the student (the final model: the imitator; "best" is
  whichever checkpoint costs least on the validation starts, which need not be the most
  faithful one) reproduces the teacher's episode bit for bit on every validation start where the
  teacher stays on the path: A_f = 34/100 (the 100-step episode's 1/3) and the teacher's cost.
  Why exactly: no solve fails on these starts, so the teacher's schedule is a function of the
  steps since the last solve (``steps_since_event`` of the features observation), and the same
  actions on the deterministic env give the same episode. On the starts where the teacher
  itself leaves the path (it does on some: periodic 3 is a poor rule there) the student's inputs
  leave the range it was trained on and its schedule may drift from the teacher's: there the
  test asks only that the mean validation cost be within 2% of the teacher's (the off-path
  episode moved the mean by 0.5% in the runs that set this tolerance; such an episode costs
  about 20, dominated by its tracking error, so its solves barely move it). The same holds for
  the LSTM student (which can count steps: it matched the teacher on every start when this was
  written).
- Its checkpoints (final and best) reload and reproduce the run's validation episodes exactly,
  and re-evaluation scores them under other evaluation settings.
- A lookahead teacher (plant model) labels the states of a guarded run, and its simulated
  steps are reported apart from the student's env steps.
- The study search space (from the bounds) holds only valid configurations.
- Bad hyperparameters are refused naming the field.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from worker.agents.imitation import RecurrentImitationAgent
from worker.agents.learning import load_trained_policy, reevaluate, train_learned
from worker.config import RunConfig, ScenarioConfig
from worker.config.algorithms import validate_hyperparameters
from worker.config.sink import MODEL_BEST, MODEL_FINAL, SET_VALIDATION, MemorySink
from worker.config.study import default_search_space
from worker.empc.env import EventTriggeredMPCEnv
from worker.empc.evaluation import evaluate_set
from worker.runner.training import evaluate_baseline

VALIDATION_STARTS = 5
COST_TOLERANCE = 0.02  # relative, on the mean validation cost (module docstring)
PERIODIC_3_A_F = 34 / 100  # solves at steps 0, 3, ..., 99 of a 100-step episode

PROTOCOL: dict[str, Any] = {
    "rho_c": 0.01,
    "seed": 0,
    "eval_every_episodes": 4,
    "observation": {"kind": "features", "normalize": True},
    "evaluation": {"validation_starts": VALIDATION_STARTS, "test_starts": 0},
}
PERIODIC_3_TEACHER = {"kind": "base_rule", "base_rule": "periodic", "base_period_steps": 3}


def _imitation_config(student: dict[str, Any]) -> RunConfig:
    noise = ScenarioConfig().initial_state_noise
    values: dict[str, Any] = {
        **PROTOCOL,
        "algorithm": "imitation",
        "total_steps": 2_000,
        "scenario": {"train_initial_state_noise": noise},
        "hyperparameters": {
            "teacher": PERIODIC_3_TEACHER,
            "episodes_per_iteration": 4,
            "hidden_sizes": [32, 32],
            "epochs": 50,
            "batch_size": 64,
            "learning_rate": 3e-3,
            **student,
        },
    }
    return RunConfig.model_validate(values)


def _validation(episodes: list[Any], model: str) -> list[Any]:
    chosen = [e for e in episodes if e.model == model and e.set == SET_VALIDATION]
    return sorted(chosen, key=lambda e: e.index)


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize("student", [{}, {"lstm_size": 32}], ids=["mlp", "lstm"])
def test_imitating_periodic_3_reaches_its_rate_and_cost_and_reloads(
    student: dict[str, Any], tmp_path: Path
) -> None:
    config = _imitation_config(student)
    result = train_learned(config, MemorySink(), output_dir=tmp_path)
    teacher = evaluate_baseline(
        RunConfig.model_validate(
            {**PROTOCOL, "algorithm": "periodic", "hyperparameters": {"period_steps": 3}}
        ),
        MemorySink(),
    )
    student_episodes = _validation(result.evaluation_episodes, MODEL_FINAL)
    reference = _validation(teacher.evaluation_episodes, MODEL_FINAL)
    assert len(student_episodes) == len(reference) == VALIDATION_STARTS
    on_path = [i for i, e in enumerate(reference) if e.outcome == "ok"]
    assert len(on_path) >= VALIDATION_STARTS // 2  # what the exact check stands on
    assert [student_episodes[i].A_f for i in on_path] == [PERIODIC_3_A_F] * len(on_path)
    assert [student_episodes[i].cost for i in on_path] == [reference[i].cost for i in on_path]
    teacher_cost = float(np.mean([e.cost for e in reference]))
    student_cost = float(np.mean([e.cost for e in student_episodes]))
    assert abs(student_cost - teacher_cost) <= COST_TOLERANCE * teacher_cost, (
        [e.cost for e in student_episodes],
        [e.cost for e in reference],
    )
    # The teacher was a rule: it simulated nothing; every student step was labelled.
    assert result.evaluation["training"]["imitation_teacher_simulated_steps"] == 0
    assert result.evaluation["training"]["imitation_labelled_states"] == config.total_steps
    assert result.evaluation["training"]["imitation_iterations"] == config.total_steps // 400

    # Both checkpoints reload and reproduce the run's validation episodes exactly.
    env = EventTriggeredMPCEnv(config)
    for model in (MODEL_FINAL, MODEL_BEST):
        policy = load_trained_policy(config, Path(result.artifacts[model]))
        again = evaluate_set(policy, config, SET_VALIDATION, env)
        recorded = _validation(result.evaluation_episodes, model)
        assert [e.cost for e in again] == [e.cost for e in recorded], model
        assert [e.A_f for e in again] == [e.A_f for e in recorded], model


def test_a_guarded_run_with_a_lookahead_teacher_reports_the_teachers_steps() -> None:
    """Short episodes (10 steps): the plant lookahead teacher labels every state of a guarded
    run; its simulated steps are counted apart from the student's env steps."""
    config = RunConfig.model_validate(
        {
            "algorithm": "imitation",
            "rho_c": 0.01,
            "seed": 2,
            "total_steps": 40,
            "eval_every_episodes": 2,
            "scenario": {"episode_duration_s": 2.0},
            "observation": {"kind": "features", "normalize": True},
            "guard": {"max_steps_since_event": 5, "max_tracking_error_m": 0.1},
            "evaluation": {"validation_starts": 2, "test_starts": 2},
            "hyperparameters": {
                "teacher": {"model": "plant"},
                "episodes_per_iteration": 2,
                "hidden_sizes": [8],
                "epochs": 2,
            },
        }
    )
    result = train_learned(config, MemorySink())
    summary = result.summary
    training = result.evaluation["training"]
    assert training["imitation_labelled_states"] == 40
    assert training["imitation_iterations"] == 2
    # Every decision but each episode's forced first step simulates both branches' futures.
    assert training["imitation_teacher_simulated_steps"] >= 4 * 9
    assert training["imitation_teacher_seconds"] > 0
    assert np.isfinite(summary["cost"]) and summary["guard_solves"] >= 0


def test_the_study_search_space_is_the_dagger_settings_and_its_corners_are_valid() -> None:
    space = {parameter["name"]: parameter for parameter in default_search_space("imitation")}
    assert {
        "beta_initial",
        "beta_final",
        "episodes_per_iteration",
        "epochs",
        "learning_rate",
    } <= set(space)
    for corner in ("low", "high"):
        values = {name: parameter[corner] for name, parameter in space.items()}
        validate_hyperparameters("imitation", values)  # every corner of the space is a config


@pytest.mark.parametrize(
    ("hyperparameters", "field"),
    [
        ({"epochs": 0}, ("epochs",)),
        ({"learning_rate": 0.0}, ("learning_rate",)),
        ({"episodes_per_iteration": 0}, ("episodes_per_iteration",)),
        ({"beta_initial": 1.5}, ("beta_initial",)),
        ({"beta_final": -0.1}, ("beta_final",)),
        ({"hidden_sizes": []}, ("hidden_sizes",)),
        ({"teacher": {"model": "oracle"}}, ("teacher", "model")),
        ({"teacher": {"passes": 0}}, ("teacher", "passes")),
        ({"teacher": {"kind": "rule"}}, ("teacher", "kind")),
        (
            {"teacher": {"base_variant": "tracking_error_or_steps"}},
            ("teacher", "base_max_steps"),
        ),
        ({"unknown": 1}, ("unknown",)),
    ],
)
def test_bad_hyperparameters_are_refused_naming_the_field(
    hyperparameters: dict[str, Any], field: tuple[str, ...]
) -> None:
    with pytest.raises(ValidationError) as caught:
        RunConfig.model_validate(
            {"algorithm": "imitation", "rho_c": 0.01, "hyperparameters": hyperparameters}
        )
    locations = [tuple(error["loc"]) for error in caught.value.errors()]
    assert any(location[-len(field) :] == field for location in locations), locations


def test_stored_checkpoints_are_reevaluated_under_other_evaluation_settings(tmp_path: Path) -> None:
    """Re-evaluation (``empc evaluate``) scores the stored checkpoints: the same validation
    episodes as the run's, and more test starts when asked."""
    config = RunConfig.model_validate(
        {
            "algorithm": "imitation",
            "rho_c": 0.01,
            "seed": 4,
            "total_steps": 40,
            "eval_every_episodes": 2,
            "scenario": {"episode_duration_s": 2.0},
            "observation": {"kind": "features", "normalize": True},
            "evaluation": {"validation_starts": 2, "test_starts": 2},
            "hyperparameters": {
                "teacher": PERIODIC_3_TEACHER,
                "episodes_per_iteration": 2,
                "hidden_sizes": [8],
                "epochs": 5,
            },
        }
    )
    result = train_learned(config, MemorySink(), output_dir=tmp_path)
    again = RunConfig.model_validate(
        {
            **config.model_dump(mode="json"),
            "evaluation": {"validation_starts": 2, "test_starts": 3},
            "reevaluation": {"source_run_id": 1, "checkpoints": result.artifacts},
        }
    )
    rescored = reevaluate(again, MemorySink())
    for model in (MODEL_FINAL, MODEL_BEST):
        recorded = _validation(result.evaluation_episodes, model)
        assert [e.cost for e in _validation(rescored.evaluation_episodes, model)] == [
            e.cost for e in recorded
        ], model
    tests = [e for e in rescored.evaluation_episodes if e.set == "test" and e.model == MODEL_FINAL]
    assert len(tests) == 3


def test_the_lstm_student_trains_on_episodes_and_its_checkpoints_reproduce(tmp_path: Path) -> None:
    """With ``lstm_size`` the student carries an LSTM state through the episode; its final and
    best checkpoints reload as LSTM students and reproduce the run's validation episodes."""
    config = RunConfig.model_validate(
        {
            "algorithm": "imitation",
            "rho_c": 0.01,
            "seed": 5,
            "total_steps": 55,  # the budget ends inside an episode: a truncated sequence
            "eval_every_episodes": 2,
            "scenario": {"episode_duration_s": 2.0},
            "observation": {"kind": "features", "normalize": True},
            "guard": {"max_steps_since_event": 5},
            "evaluation": {"validation_starts": 2, "test_starts": 0},
            "hyperparameters": {
                "teacher": PERIODIC_3_TEACHER,
                "episodes_per_iteration": 2,
                "hidden_sizes": [8],
                "lstm_size": 8,
                "epochs": 5,
                "batch_size": 20,
            },
        }
    )
    result = train_learned(config, MemorySink(), output_dir=tmp_path)
    assert (
        result.evaluation["training"]["imitation_iterations"] == 3
    )  # after episodes 2, 4 and the budget
    env = EventTriggeredMPCEnv(config)
    for model in (MODEL_FINAL, MODEL_BEST):
        policy = load_trained_policy(config, Path(result.artifacts[model]))
        assert isinstance(policy.agent, RecurrentImitationAgent)
        again = evaluate_set(policy, config, SET_VALIDATION, env)
        recorded = _validation(result.evaluation_episodes, model)
        assert [e.cost for e in again] == [e.cost for e in recorded], model

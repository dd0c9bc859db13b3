"""The search space and the refused inputs, without a database (``worker.config.study``)."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from worker.config import RunConfig
from worker.config.study import (
    MAX_TRIALS,
    default_search_space,
    resolve_study,
    trial_config,
)


def _space(algorithm: str) -> dict[str, dict]:
    return {p["name"]: p for p in default_search_space(algorithm)}


def _refusals(body: dict) -> dict[str, str]:
    with pytest.raises(ValidationError) as caught:
        resolve_study(body)
    return {".".join(map(str, e["loc"])): e["msg"] for e in caught.value.errors()}


def test_default_space_follows_the_bounds_on_a_log_scale_where_they_span_decades() -> None:
    space = _space("ddqn")
    # learning_rate in (0, 1]: a log scale from 1e-6 (an exclusive zero bound has no log).
    assert space["learning_rate"] == {
        "name": "learning_rate",
        "type": "float",
        "low": 1e-6,
        "high": 1.0,
        "log": True,
    }
    assert space["gamma"] == {
        "name": "gamma",
        "type": "float",
        "low": 0.0,
        "high": 1.0,
        "log": False,
    }
    assert space["batch_size"] == {
        "name": "batch_size",
        "type": "int",
        "low": 1,
        "high": 4096,
        "log": True,
    }
    assert space["buffer_size"]["low"] == 10 and space["buffer_size"]["log"]
    assert space["learning_starts"]["low"] == 1  # [0, 1e7] searched from 1 on a log scale
    assert "hidden_sizes" not in space  # a list: fixed, never searched
    ppo = _space("ppo")
    assert ppo["separate_networks"] == {
        "name": "separate_networks",
        "type": "categorical",
        "choices": [False, True],
    }


def test_the_issue_body_works_with_every_other_field_at_its_default() -> None:
    plan = resolve_study(
        {"algorithm": "ddqn", "rho_c": 0.01, "n_trials": 6, "config": {"total_steps": 600}}
    )
    assert plan.n_trials == 6 and plan.sampler == "tpe" and plan.pruner == "median"
    assert plan.seeds_per_trial == 1 and plan.objective == "cost"  # no validation starts
    assert plan.base_config["total_steps"] == 600 and plan.base_config["rho_c"] == 0.01
    assert [p["name"] for p in plan.search_space] == [
        p["name"] for p in default_search_space("ddqn")
    ]
    with_validation = resolve_study(
        {"algorithm": "ddqn", "config": {"evaluation": {"validation_starts": 2}}}
    )
    assert with_validation.objective == "validation_cost"


def test_a_restricted_space_keeps_the_given_bounds_and_choices() -> None:
    plan = resolve_study(
        {
            "algorithm": "ddqn",
            "search_space": {
                "learning_rate": {"low": 1e-5, "high": 1e-2},
                "gamma": {"low": 0.9, "high": 0.999},
                "batch_size": {"choices": [32, 64]},
                "train_freq": {},
            },
        }
    )
    space = {p["name"]: p for p in plan.search_space}
    assert space["learning_rate"] == {
        "name": "learning_rate",
        "type": "float",
        "low": 1e-5,
        "high": 1e-2,
        "log": True,
    }
    assert space["gamma"]["log"] is False
    assert space["batch_size"] == {"name": "batch_size", "type": "categorical", "choices": [32, 64]}
    assert space["train_freq"] == _space("ddqn")["train_freq"]


def test_refused_inputs_name_their_field() -> None:
    assert (
        "not a hyperparameter of ddqn"
        in _refusals({"algorithm": "ddqn", "search_space": {"learning_rat": {}}})[
            "search_space.learning_rat"
        ]
    )
    outside = _refusals(
        {"algorithm": "ddqn", "search_space": {"gamma": {"low": -0.5, "high": 1.5}}}
    )
    assert "own bounds" in outside["search_space.gamma.low"]
    assert "own bounds" in outside["search_space.gamma.high"]
    assert (
        "own bounds"
        in _refusals(
            {"algorithm": "ddqn", "search_space": {"batch_size": {"choices": [64, 5000]}}}
        )["search_space.batch_size.choices.1"]
    )
    assert (
        "must be >= low"
        in _refusals({"algorithm": "ddqn", "search_space": {"gamma": {"low": 0.99, "high": 0.9}}})[
            "search_space.gamma.high"
        ]
    )
    assert (
        "less than or equal to 1000"
        in _refusals({"algorithm": "ddqn", "n_trials": MAX_TRIALS + 1})["n_trials"]
    )
    assert (
        "set by the study"
        in _refusals({"algorithm": "ddqn", "config": {"algorithm": "ppo"}})["config.algorithm"]
    )
    assert (
        "greater than 0"
        in _refusals({"algorithm": "ddqn", "config": {"total_steps": 0}})["config.total_steps"]
    )
    assert "learned algorithm" in _refusals({"algorithm": "periodic"})["algorithm"]
    assert (
        "cannot be searched"
        in _refusals({"algorithm": "ddqn", "search_space": {"hidden_sizes": {}}})[
            "search_space.hidden_sizes"
        ]
    )
    assert (
        "also in the search space"
        in _refusals(
            {"algorithm": "ddqn", "hyperparameters": {"gamma": 0.9}, "search_space": {"gamma": {}}}
        )["hyperparameters.gamma"]
    )
    assert (
        "log scale needs low > 0"
        in _refusals({"algorithm": "ddqn", "search_space": {"gamma": {"low": 0.0, "log": True}}})[
            "search_space.gamma.log"
        ]
    )


def test_a_trial_config_is_the_base_with_the_params_and_seed() -> None:
    plan = resolve_study(
        {
            "algorithm": "ddqn",
            "hyperparameters": {"hidden_sizes": [8]},
            "search_space": {"gamma": {}},
        }
    )
    config = trial_config(plan.base_config, {"gamma": 0.5}, seed=3)
    parsed = RunConfig.model_validate(config)
    assert parsed.seed == 3 and parsed.hyperparameters["gamma"] == 0.5
    assert parsed.hyperparameters["hidden_sizes"] == [8]
    with pytest.raises(ValueError, match=r"hyperparameters\.gamma"):
        trial_config(plan.base_config, {"gamma": 2.0}, seed=0)

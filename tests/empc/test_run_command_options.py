"""`empc run` command-line options map onto RunConfig fields (no simulation needed)."""

from __future__ import annotations

import argparse

import pytest

from worker import run_command
from worker.config import RunConfig


def _config(*argv: str) -> RunConfig:
    parser = argparse.ArgumentParser()
    run_command.add_arguments(parser)
    return run_command.build_config(parser.parse_args(list(argv)))


def test_scenario_options_combine() -> None:
    config = _config("--algorithm", "ddqn", "--observe-steps-since-event", "--path-period-m", "100")
    assert config.scenario.observe_steps_since_event is True
    assert config.scenario.path_period_m == 100.0


def test_defaults_keep_the_paper_observation() -> None:
    config = _config("--algorithm", "ddqn", "--steps", "500")
    assert config.scenario.observe_steps_since_event is False
    assert config.total_steps == 500


def test_bad_value_names_the_field() -> None:
    with pytest.raises(ValueError, match="rho_c"):
        _config("--algorithm", "ddqn", "--rho-c", "-1")
    with pytest.raises(ValueError, match="hyperparameters"):
        _config("--algorithm", "ddqn", "--hyperparameters", "{not json")

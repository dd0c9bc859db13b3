"""`empc run` command-line options map onto RunConfig fields (no simulation needed)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from worker.cli import run as run_command
from worker.config import RunConfig
from worker.config.paths import SinePath


def _config(*argv: str) -> RunConfig:
    parser = argparse.ArgumentParser()
    run_command.add_arguments(parser)
    return run_command.build_config(parser.parse_args(list(argv)))


def test_scenario_options_combine() -> None:
    config = _config("--algorithm", "ddqn", "--observe-steps-since-event", "--path-period-m", "100")
    assert config.observation.steps_since_event is True
    assert isinstance(config.scenario.path, SinePath)
    assert config.scenario.path.period_m == 100.0


def test_observe_option_combines_with_a_config_file_and_set_items(tmp_path: Path) -> None:
    path = tmp_path / "config.json"
    path.write_text(json.dumps({"algorithm": "ddqn", "observation": {"normalize": True}}))
    config = _config("--config", str(path), "--observe-steps-since-event")
    assert config.observation.steps_since_event and config.observation.normalize
    config = _config(
        "--algorithm",
        "ddqn",
        "--set",
        "observation.kind=features",
        "--set",
        "guard.max_steps_since_event=4",
        "--set",
        "reward_scale=10",
    )
    assert config.observation.kind == "features" and config.guard.max_steps_since_event == 4
    assert config.reward_scale == 10.0
    with pytest.raises(ValueError, match=r"^observation\.steps_since_event: "):
        _config(
            "--algorithm",
            "ddqn",
            "--observe-steps-since-event",
            "--set",
            "observation.kind=features",
        )


def test_defaults_keep_the_paper_observation() -> None:
    config = _config("--algorithm", "ddqn", "--steps", "500")
    assert config.observation.steps_since_event is False
    assert config.observation.kind == "paper" and not config.observation.normalize
    assert not config.guard.enabled and config.reward_scale == 1.0
    assert config.total_steps == 500


def test_bad_value_names_the_field() -> None:
    with pytest.raises(ValueError, match="rho_c"):
        _config("--algorithm", "ddqn", "--rho-c", "-1")
    with pytest.raises(ValueError, match="hyperparameters"):
        _config("--algorithm", "ddqn", "--hyperparameters", "{not json")

"""Learned runs leave nothing in the system temp directory (SB3's default logger made an empty
``SB3-<date>`` folder there on every ``learn``)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

from worker.agents.learning import train_learned
from worker.config import RunConfig
from worker.config.sink import MemorySink

SB3_ALGORITHMS = ("ddqn", "ddqn_per", "ppo", "ppo_lstm")
TINY: dict[str, dict[str, object]] = {
    "ddqn": {"hidden_sizes": [8], "learning_starts": 20, "buffer_size": 100},
    "ddqn_per": {"hidden_sizes": [8], "learning_starts": 20, "buffer_size": 100},
    "ppo": {"hidden_sizes": [8], "n_steps": 40, "batch_size": 20, "n_epochs": 1},
    "ppo_lstm": {
        "hidden_sizes": [8],
        "lstm_hidden_size": 4,
        "n_steps": 40,
        "batch_size": 20,
        "n_epochs": 1,
    },
}

LEAN = "lean update (functional forwards, autograd.grad, fused Adam kernel), eager"
LEARNER_PATHS = {
    "ddqn": LEAN,
    "ddqn_per": LEAN,
    "ppo": "SB3's PPO, eager",
    "ppo_lstm": (
        "rollouts: lean rollouts (LeanRolloutForward under inference_mode); "
        "train(): sb3-contrib's, eager"
    ),
}


@pytest.mark.timeout(300)
@pytest.mark.parametrize("algorithm", SB3_ALGORITHMS)
def test_a_learned_run_leaves_no_sb3_folder_in_the_temp_dir(
    algorithm: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    temp_dir = tmp_path / "system-temp"
    temp_dir.mkdir()
    monkeypatch.setenv("TMPDIR", str(temp_dir))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", None)  # gettempdir() reads TMPDIR again
    assert tempfile.gettempdir() == str(temp_dir)
    config = RunConfig(
        algorithm=algorithm,
        seed=0,
        total_steps=80,
        eval_every_episodes=1,  # a periodic evaluation between training episodes
        scenario={"episode_duration_s": 4.0},
        hyperparameters=TINY[algorithm],
    )
    result = train_learned(config, MemorySink())
    assert result.summary["A_f"] >= 0.0  # the run trained and evaluated
    assert result.evaluation["learner_path"] == LEARNER_PATHS[algorithm]  # what ran, recorded
    assert sorted(p.name for p in temp_dir.iterdir() if p.name.startswith("SB3-")) == []

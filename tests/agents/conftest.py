"""One torch thread in every agents test, as in worker processes (2 shared cores: threads thrash)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
import torch

from worker.config import RunConfig
from worker.config.algorithms import ALGORITHMS


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(1)


# --- a tiny learned run on the real eMPC env (tests/agents) ---------------------------------

TINY_SCENARIO = {"episode_duration_s": 2.0}  # 10 steps per episode
EPISODE_STEPS = 10


def tiny_config(algorithm: str, **overrides: Any) -> RunConfig:
    hyperparameters = dict(ALGORITHMS[algorithm].test_hyperparameters)
    if algorithm in ("ddqn_lstm", "ddqn_lstm_per"):
        hyperparameters["learning_starts"] = 20
    if algorithm in ("ppo", "ppo_lstm"):
        # SB3 collects whole rollouts: keep the budget a multiple of n_steps
        hyperparameters.update(n_steps=40, batch_size=20)
    values: dict[str, Any] = {
        "algorithm": algorithm,
        "rho_c": 0.01,
        "seed": 1,
        "total_steps": 80,
        "eval_every_episodes": 3,
        "eval_random_episodes": 1,
        "scenario": TINY_SCENARIO,
        "hyperparameters": hyperparameters,
    }
    values.update(overrides)
    return RunConfig.model_validate(values)

"""Slow: ddqn actually learns when to trigger (rho_c = 0.01, short budget, paper hyperparameters)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from worker.agents.learning import load_trained_policy
from worker.config import RunConfig
from worker.config.sink import MemorySink
from worker.empc.evaluation import evaluate
from worker.empc.triggers import RandomTrigger
from worker.runner.training import train

TRAIN_STEPS = 5000  # 50 episodes
RANDOM_EPISODES = 10


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_ddqn_beats_random_triggering_at_the_same_rate(tmp_path: Path) -> None:
    # With the paper's 12-number observation a 5000-step budget only learns to trigger almost
    # always; observing the steps since the last event (a scenario option) lets the same DDQN
    # learn the sparse timing within the budget of a test.
    config = RunConfig(
        algorithm="ddqn",
        rho_c=0.01,
        seed=0,
        total_steps=TRAIN_STEPS,
        eval_every_episodes=5,
        scenario={"observe_steps_since_event": True},
    )
    result = train(config, MemorySink(), output_dir=tmp_path)
    learned = evaluate(load_trained_policy(config, Path(result.artifacts["best"])), config, seed=0)
    assert 0.05 < learned.A_f < 0.9  # it learned to skip triggers, not to always or never trigger

    random_costs = [
        evaluate(RandomTrigger(learned.A_f, seed=seed), config, seed=seed).cost
        for seed in range(RANDOM_EPISODES)
    ]
    assert learned.cost < float(np.median(random_costs)), (learned.cost, learned.A_f, random_costs)
    # ... and it is better than re-solving at every step, which costs about 1.06 at rho_c = 0.01
    always = evaluate(RandomTrigger(1.0, seed=0), config, seed=0)
    assert learned.cost < always.cost

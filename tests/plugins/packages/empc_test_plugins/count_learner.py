"""A learned plugin's ``Agent``: steps the env while "training", acts periodically, and saves its
period as a JSON checkpoint (so loading the best checkpoint goes through the plugin's class)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from worker.agents.base import Agent, AgentContext, EpisodeDriver, StepHook


class CountLearner(Agent):
    algorithm = "count_learner"
    checkpoint_suffix = ".json"

    def __init__(self, context: AgentContext) -> None:
        self.context = context
        self.period_steps = int(context.hyperparameters.period_steps)

    def learn(self, total_steps: int, on_step: StepHook) -> None:
        driver = EpisodeDriver(self.context.env, self.context.seed)
        driver.run(total_steps, lambda observation: 1, lambda transition: None, on_step)

    def initial_state(self) -> Any:
        return 0

    def predict(self, observation: np.ndarray, state: Any) -> tuple[int, Any]:
        step = int(state or 0)
        return int(step % self.period_steps == 0), step + 1

    def save(self, path: Path) -> None:
        path.write_text(json.dumps({"period_steps": self.period_steps}))

    @classmethod
    def load(cls, path: Path, context: AgentContext) -> Agent:
        agent = cls(context)
        agent.period_steps = int(json.loads(Path(path).read_text())["period_steps"])
        return agent

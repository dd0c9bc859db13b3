"""The error-growth trigger policy (imported by the worker only, when a run builds it)."""

from __future__ import annotations

from typing import Any

from empc_error_growth.spec import ErrorGrowthHyperparameters


class ErrorGrowthTrigger:
    """Solve when |tracking error| grew by ``growth_m`` since the last solve, or every
    ``max_steps`` steps.

    ``act`` sees the info of the env's last ``reset``/``step``: ``info["a"]`` is the action the
    env executed on that step (1 also when the first-step rule or the guard forced a solve), so
    the error at the last solve is tracked from what happened, not from what was asked.
    """

    def __init__(self, hyperparameters: ErrorGrowthHyperparameters, config: Any) -> None:
        self.growth_m = hyperparameters.growth_m
        self.max_steps = hyperparameters.max_steps
        self._error_at_solve: float | None = None
        self._error_at_last_decision: float | None = None

    def reset(self) -> None:
        self._error_at_solve = None
        self._error_at_last_decision = None

    def act(self, observation: Any, info: dict[str, Any]) -> int:
        error = abs(float(info["tracking_error"]))
        if int(info.get("a", 0)) == 1 and self._error_at_last_decision is not None:
            self._error_at_solve = self._error_at_last_decision  # the last step solved
        self._error_at_last_decision = error
        if self._error_at_solve is None:
            return 1  # nothing solved yet in this episode
        grew = error - self._error_at_solve >= self.growth_m
        stale = int(info.get("steps_since_event", 0)) >= self.max_steps
        return int(grew or stale)

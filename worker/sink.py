"""How training reports what happens, without knowing where it goes.

``worker.training.train`` calls a ``TrainingSink``; the worker's database sink writes rows, the
console sink prints a progress bar, tests collect records in memory. Records are plain data
(floats, ints, numpy arrays in traces) so that any sink can serialise them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

# Per-step arrays of one episode trace, in this order. Every array has one entry per env step.
TRACE_FIELDS: tuple[str, ...] = (
    "t",  # s, time at the end of the step
    "l_x",  # m
    "l_y",  # m
    "l_y_ref",  # m, reference lateral position at l_x
    "tracking_error",  # m, l_y - l_y_ref
    "a",  # 0/1 trigger command
    "T_f",  # N*m, applied front axle torque
    "beta_f",  # rad, applied front steering angle
    "stage_cost",  # l(x_hat, u) after the step
    "solver_status",  # 0 = no solve, 1 = solved, 2 = solver failed (fallback applied)
    "solve_time_s",  # s, wall time of this step's MPC solve (0 when not triggered)
    "steps_since_event",  # steps since the last successful trigger, after this step
)

# A run's summary: means over the episodes of its final evaluation (1 deterministic episode
# plus config.eval_random_episodes from randomised initial states), the spread of the Table I
# metrics over those episodes (population std, 0 for a single episode), and its wall time.
SUMMARY_KEYS: tuple[str, ...] = (
    "return",
    "cost",
    "A_f",
    "E_mpc",
    "mpc_solves",
    "mpc_time_s",
    "wall_time_s",
    "cost_std",
    "A_f_std",
    "E_mpc_std",
)
# summary key of a spread -> the per-episode attribute it is taken over
SPREAD_KEYS: dict[str, str] = {"cost_std": "cost", "A_f_std": "A_f", "E_mpc_std": "E_mpc"}


class EvaluatedEpisode(Protocol):
    """What a summary is computed from (``worker.empc.evaluation.EpisodeEvaluation``)."""

    @property
    def return_(self) -> float: ...
    @property
    def cost(self) -> float: ...
    @property
    def A_f(self) -> float: ...
    @property
    def E_mpc(self) -> float: ...
    @property
    def mpc_solves(self) -> int: ...
    @property
    def mpc_time_s(self) -> float: ...


def summarize_episodes(episodes: Sequence[EvaluatedEpisode]) -> dict[str, float]:
    """Every summary key but ``wall_time_s`` from the final evaluation's episodes.

    No episodes (a run stopped before its first) gives zeros, so a stopped run still has a
    complete, finite summary.
    """
    if not episodes:
        return {key: 0.0 for key in SUMMARY_KEYS if key != "wall_time_s"}
    summary = {
        "return": float(np.mean([e.return_ for e in episodes])),
        "cost": float(np.mean([e.cost for e in episodes])),
        "A_f": float(np.mean([e.A_f for e in episodes])),
        "E_mpc": float(np.mean([e.E_mpc for e in episodes])),
        "mpc_solves": float(np.mean([float(e.mpc_solves) for e in episodes])),
        "mpc_time_s": float(np.mean([e.mpc_time_s for e in episodes])),
    }
    for key, attribute in SPREAD_KEYS.items():
        summary[key] = float(np.std([getattr(e, attribute) for e in episodes]))
    return summary


@dataclass(frozen=True)
class EpisodeRecord:
    """One finished training episode (baselines: one evaluation episode)."""

    episode: int  # 0-based index within the run
    env_step: int  # total env steps taken when the episode ended
    train_return: float
    A_f: float
    E_mpc: float
    length: int


@dataclass(frozen=True)
class EvaluationRecord:
    """A deterministic evaluation that followed training episode ``episode``."""

    episode: int
    env_step: int
    eval_return: float
    cost: float  # = -eval_return, as Table I prints it
    A_f: float
    E_mpc: float
    mpc_solves: int
    mpc_time_s: float
    trace: dict[str, np.ndarray] | None = None  # keys TRACE_FIELDS


@dataclass
class RunResult:
    """What ``train`` returns: the final evaluation as summary plus saved files."""

    summary: dict[str, float]  # keys SUMMARY_KEYS
    artifacts: dict[str, str] = field(default_factory=dict)  # kind ("final", "best") -> file path
    stopped_early: bool = False


@runtime_checkable
class TrainingSink(Protocol):
    def episode_finished(self, record: EpisodeRecord) -> None: ...

    def evaluation_finished(self, record: EvaluationRecord) -> None: ...

    def progress(self, fraction: float) -> None: ...

    def log(self, message: str) -> None: ...

    def should_stop(self) -> bool:
        """True when training must stop (cancel, shutdown); checked at least once per episode."""
        ...


class MemorySink:
    """Collects everything in lists; for tests and for scripts."""

    def __init__(self, stop_after_episodes: int | None = None) -> None:
        self.episodes: list[EpisodeRecord] = []
        self.evaluations: list[EvaluationRecord] = []
        self.progress_values: list[float] = []
        self.messages: list[str] = []
        self._stop_after = stop_after_episodes

    def episode_finished(self, record: EpisodeRecord) -> None:
        self.episodes.append(record)

    def evaluation_finished(self, record: EvaluationRecord) -> None:
        self.evaluations.append(record)

    def progress(self, fraction: float) -> None:
        self.progress_values.append(fraction)

    def log(self, message: str) -> None:
        self.messages.append(message)

    def should_stop(self) -> bool:
        return self._stop_after is not None and len(self.episodes) >= self._stop_after

"""How training reports what happens, without knowing where it goes.

``worker.runner.training.train`` calls a ``TrainingSink``; the worker's database sink writes rows, the
console sink prints a progress bar, tests collect records in memory. Records are plain data
(floats, ints, numpy arrays in traces) so that any sink can serialise them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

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
    "forced",  # 1 when the guard (config.guard) forced this step's solve, else 0 (step 0: 0)
)

# A run's summary: means over the scored episodes of its final evaluation (the test starts when
# config.evaluation.test_starts > 0, else the x0 episodes plus config.eval_random_episodes
# randomised ones), the spread of the Table I metrics over those episodes (population std, 0 for
# a single episode), the outcome counts over them, and its wall time. Optional keys (absent when
# they do not apply): validation_cost (the final model's mean cost on the validation starts) and
# best_* (the checkpoint selected on validation starts, scored on the same episodes).
# guard_solves: the mean number of solves per scored episode that the guard forced.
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
    "outcome_ok",
    "outcome_off_path",
    "outcome_left_band",
    "validation_cost",
    "best_cost",
    "best_A_f",
    "best_E_mpc",
    "guard_solves",
)
OPTIONAL_SUMMARY_KEYS: frozenset[str] = frozenset(
    {"validation_cost", "best_cost", "best_A_f", "best_E_mpc"}
)
REQUIRED_SUMMARY_KEYS: tuple[str, ...] = tuple(
    key for key in SUMMARY_KEYS if key not in OPTIONAL_SUMMARY_KEYS
)

# Per-episode outcome of an evaluation episode.
OUTCOME_OK = "ok"
OUTCOME_OFF_PATH = "off_path"  # stayed inside the band but E_mpc > OFF_PATH_E_MPC
OUTCOME_LEFT_BAND = "left_band"  # terminated: squared tracking error beyond the band
OUTCOMES: tuple[str, ...] = (OUTCOME_OK, OUTCOME_OFF_PATH, OUTCOME_LEFT_BAND)
# An episode whose closed-loop cost exceeds this is off the path: about 17 times the E_mpc of
# always-triggering from x0 (0.058), i.e. metres of lateral error, not a trigger-cost trade-off.
OFF_PATH_E_MPC = 1.0

# Evaluation sets of a final evaluation (worker.config.EvaluationConfig).
SET_X0 = "x0"  # the paper's initial state (config.eval_episodes episodes)
SET_RANDOM = "random"  # config.eval_random_episodes randomised starts seeded by the run's seed
SET_VALIDATION = "validation"
SET_TEST = "test"
EVALUATION_SETS: tuple[str, ...] = (SET_X0, SET_RANDOM, SET_VALIDATION, SET_TEST)
# Models of a learned run's final evaluation: the final weights, and the checkpoint selected on
# validation starts during training (only when config.evaluation.validation_starts > 0).
MODEL_FINAL = "final"
MODEL_BEST = "best"


def episode_outcome(terminated: bool, E_mpc: float) -> str:
    """``left_band`` when the episode ended early, ``off_path`` when E_mpc > 1, else ``ok``."""
    if terminated:
        return OUTCOME_LEFT_BAND
    return OUTCOME_OFF_PATH if E_mpc > OFF_PATH_E_MPC else OUTCOME_OK


# summary key of a spread -> the per-episode attribute it is taken over
SPREAD_KEYS: dict[str, str] = {"cost_std": "cost", "A_f_std": "A_f", "E_mpc_std": "E_mpc"}


class EvaluationMetrics(Protocol):
    """What an ``EvaluationRecord`` is built from: one evaluated episode's metrics."""

    @property
    def return_(self) -> float: ...
    @property
    def cost(self) -> float: ...
    @property
    def A_f(self) -> float: ...
    @property
    def E_mpc(self) -> float: ...
    @property
    def mpc_solves(self) -> float: ...
    @property
    def mpc_time_s(self) -> float: ...


class EvaluatedEpisode(EvaluationMetrics, Protocol):
    """What a summary is computed from (``worker.empc.evaluation.EpisodeEvaluation``): the
    metrics of one episode, its outcome and its guard-forced solves."""

    @property
    def mpc_solves(self) -> int: ...
    @property
    def outcome(self) -> str: ...
    @property
    def guard_solves(self) -> int: ...


def summarize_episodes(episodes: Sequence[EvaluatedEpisode]) -> dict[str, float]:
    """The required summary keys but ``wall_time_s`` from the scored episodes.

    No episodes (a run stopped before its first) gives zeros, so a stopped run still has a
    complete, finite summary.
    """
    if not episodes:
        return {key: 0.0 for key in REQUIRED_SUMMARY_KEYS if key != "wall_time_s"}
    summary = {
        "return": float(np.mean([e.return_ for e in episodes])),
        "cost": float(np.mean([e.cost for e in episodes])),
        "A_f": float(np.mean([e.A_f for e in episodes])),
        "E_mpc": float(np.mean([e.E_mpc for e in episodes])),
        "mpc_solves": float(np.mean([float(e.mpc_solves) for e in episodes])),
        "mpc_time_s": float(np.mean([e.mpc_time_s for e in episodes])),
        "guard_solves": float(np.mean([float(e.guard_solves) for e in episodes])),
    }
    for key, attribute in SPREAD_KEYS.items():
        summary[key] = float(np.std([getattr(e, attribute) for e in episodes]))
    for outcome in OUTCOMES:
        summary[f"outcome_{outcome}"] = float(sum(e.outcome == outcome for e in episodes))
    return summary


@dataclass(frozen=True)
class EvaluatedEpisodeRecord:
    """One episode of a final evaluation (or of a re-evaluation), without its trace.

    ``(model, set, index)`` identifies it within a run: ``index`` is the start's position in
    its set, so test episode 7 of two runs with the same ``evaluation.starts_seed`` started from
    the same state (paired comparisons).
    """

    model: str  # MODEL_FINAL or MODEL_BEST
    set: str  # one of EVALUATION_SETS
    index: int
    return_: float
    cost: float
    A_f: float
    E_mpc: float
    mpc_solves: int
    mpc_time_s: float
    length: int
    outcome: str  # one of OUTCOMES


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
    # Mean cost over the validation starts at this point of training (checkpoint selection);
    # None when the run has no validation starts.
    validation_cost: float | None = None

    @classmethod
    def of(
        cls,
        metrics: EvaluationMetrics | Mapping[str, float],
        *,
        episode: int,
        env_step: int,
        trace: dict[str, np.ndarray] | None = None,
        validation_cost: float | None = None,
    ) -> EvaluationRecord:
        """The record of an evaluation after episode ``episode``: ``metrics`` is one evaluated
        episode (``worker.empc.evaluation.EpisodeEvaluation``) or a run summary (its "return",
        "cost", "A_f", "E_mpc", "mpc_solves", "mpc_time_s" keys); ``mpc_solves`` is rounded
        (a summary holds the mean)."""
        if isinstance(metrics, Mapping):
            values = (
                metrics["return"],
                metrics["cost"],
                metrics["A_f"],
                metrics["E_mpc"],
                metrics["mpc_solves"],
                metrics["mpc_time_s"],
            )
        else:
            values = (
                metrics.return_,
                metrics.cost,
                metrics.A_f,
                metrics.E_mpc,
                metrics.mpc_solves,
                metrics.mpc_time_s,
            )
        eval_return, cost, A_f, E_mpc, mpc_solves, mpc_time_s = values
        return cls(
            episode=episode,
            env_step=env_step,
            eval_return=eval_return,
            cost=cost,
            A_f=A_f,
            E_mpc=E_mpc,
            mpc_solves=round(mpc_solves),
            mpc_time_s=mpc_time_s,
            trace=trace,
            validation_cost=validation_cost,
        )


@dataclass
class RunResult:
    """What ``train`` returns: the final evaluation as summary plus saved files.

    ``evaluation`` is JSON data describing the final evaluation: ``action_selection`` (the
    resolved "greedy" or "sample"), ``stale_prediction``, ``summary_set`` (the set the summary
    is taken over) and ``models``: model -> set -> aggregate (``n``, ``cost``, ``cost_std``,
    ``cost_median``, ``cost_q25``, ``cost_q75``, ``A_f``, ``E_mpc``, ``outcome_ok``,
    ``outcome_off_path``, ``outcome_left_band``); ``evaluation_episodes`` every episode of it.
    """

    summary: dict[str, float]  # keys SUMMARY_KEYS (optional ones may be absent)
    artifacts: dict[str, str] = field(default_factory=dict)  # kind ("final", "best") -> file path
    stopped_early: bool = False
    evaluation: dict[str, Any] = field(default_factory=dict)
    evaluation_episodes: list[EvaluatedEpisodeRecord] = field(default_factory=list)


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

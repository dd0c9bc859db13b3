"""The timing section: worker-minutes and wall minutes per sweep, reruns compared, the
Table I grid's wall-clock goal."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pandas as pd

from worker.config.grids.planning import LEARNER_TAG, TABLE_ONE_TAG
from worker.report.aggregation import per_sweep
from worker.report.formatting import minutes_text
from worker.report.methods import GRID_LABELS, SUCCEEDED, has_tag, sweep_grid

REPORT_WORKERS = 2  # the wall-time estimate's worker count (the project's machines: 2 cores)


TABLE_ONE_GOAL_MINUTES = 60.0  # goal: the Table I grid's wall clock on REPORT_WORKERS workers


TABLE_ONE_GOAL_SEEDS = 3  # ... at this many seeds per learner cell


@dataclass(frozen=True)
class SweepTiming:
    """What one sweep's runs took (``timing``): succeeded runs' wall_time_s, the wall-clock span."""

    sweep: str
    grid: str  # ``sweep_grid``'s label
    worker_s: float  # sum of the succeeded runs' wall_time_s
    span_s: float  # first created_at to last finished_at (NaN: no finished run)
    per_algorithm_s: pd.Series  # algorithm -> summed wall_time_s of its succeeded runs
    runs_per_algorithm: pd.Series  # algorithm -> succeeded runs
    seeds: int  # distinct seeds of the sweep's learner runs (any status)
    complete: bool  # every run of the sweep succeeded

    @property
    def minutes_on_workers(self) -> float:
        return self.worker_s / 60.0 / REPORT_WORKERS

    def minutes_per_run(self, algorithm: str) -> float:
        seconds = float(self.per_algorithm_s[algorithm])
        return seconds / 60.0 / float(self.runs_per_algorithm[algorithm])


def sweep_timing(sweep: str, rows: pd.DataFrame) -> SweepTiming:
    done = rows[rows["status"] == SUCCEEDED]
    created = pd.to_datetime(rows["created_at"], utc=True, errors="coerce")
    finished = pd.to_datetime(rows["finished_at"], utc=True, errors="coerce")
    span = float("nan")
    if finished.notna().any() and created.notna().any():
        span = (finished.max() - created.min()).total_seconds()
    wall = done["wall_time_s"].fillna(0)
    learners = rows[has_tag(rows, LEARNER_TAG)]
    return SweepTiming(
        sweep=sweep,
        grid=sweep_grid(rows),
        worker_s=float(wall.sum()),
        span_s=span,
        per_algorithm_s=wall.groupby(done["algorithm"]).sum(),
        runs_per_algorithm=done.groupby("algorithm").size(),
        seeds=int(learners["seed"].nunique()),
        complete=bool(len(rows)) and bool((rows["status"] == SUCCEEDED).all()),
    )


def _timing_row(t: SweepTiming) -> str:
    algorithms = ", ".join(f"{a} {minutes_text(float(s))}" for a, s in t.per_algorithm_s.items())
    return (
        f"| {t.sweep} | {t.grid} | {minutes_text(t.worker_s)} | "
        f"{minutes_text(t.span_s) if math.isfinite(t.span_s) else '—'} | "
        f"{minutes_text(t.worker_s / REPORT_WORKERS)} | {algorithms or '—'} |"
    )


def rerun_comparison(earlier: SweepTiming, later: SweepTiming) -> list[str]:
    """Minutes per run of each algorithm in two sweeps of one grid, and the later sweep's runs
    timed at the earlier sweep's minutes per run (so sweeps of different seed counts compare)."""
    shared = [a for a in later.runs_per_algorithm.index if a in earlier.runs_per_algorithm.index]
    lines = [
        f"Sweep {later.sweep} against sweep {earlier.sweep} ({later.grid}): mean minutes per "
        "succeeded run.",
        "",
        f"| algorithm | runs, sweep {earlier.sweep} | minutes per run, sweep {earlier.sweep} | "
        f"runs, sweep {later.sweep} | minutes per run, sweep {later.sweep} | ratio |",
        "|---|---|---|---|---|---|",
    ]
    for algorithm in shared:
        before, after = earlier.minutes_per_run(algorithm), later.minutes_per_run(algorithm)
        lines.append(
            f"| {algorithm} | {int(earlier.runs_per_algorithm[algorithm])} | {before:.2f} | "
            f"{int(later.runs_per_algorithm[algorithm])} | {after:.2f} | "
            f"{before / after:.2f}x |"
        )
    at_earlier = sum(
        earlier.minutes_per_run(a) * float(later.runs_per_algorithm[a]) for a in shared
    )
    at_later = sum(float(later.per_algorithm_s[a]) / 60.0 for a in shared)
    if at_later > 0:
        lines += [
            "",
            f"Sweep {later.sweep}'s runs of these algorithms at sweep {earlier.sweep}'s minutes "
            f"per run: {at_earlier:.1f} worker-minutes ({at_earlier / REPORT_WORKERS:.1f} on "
            f"{REPORT_WORKERS} workers); sweep {later.sweep} took {at_later:.1f} "
            f"({at_later / REPORT_WORKERS:.1f}): {at_earlier / at_later:.2f}x faster "
            "(both include whatever else their machine ran meanwhile).",
        ]
    return [*lines, ""]


def table_one_timing_goal(t: SweepTiming) -> str:
    """The goal line of the latest Table I grid sweep: 3 seeds in at most an hour on 2 workers."""
    goal = (
        f"Goal: the Table I grid at {TABLE_ONE_GOAL_SEEDS} seeds in at most "
        f"{TABLE_ONE_GOAL_MINUTES:g} minutes of wall clock on {REPORT_WORKERS} workers, by its "
        f"worker-minutes / {REPORT_WORKERS}. Sweep {t.sweep}"
    )
    if t.seeds != TABLE_ONE_GOAL_SEEDS or not t.complete:
        state = "complete" if t.complete else "partial"
        return f"{goal} ({t.seeds} seeds, {state}): not measured."
    minutes = t.minutes_on_workers
    wall = f"; wall clock measured {minutes_text(t.span_s)}" if math.isfinite(t.span_s) else ""
    verdict = (
        "**met**"
        if minutes <= TABLE_ONE_GOAL_MINUTES
        else f"**not met, by {minutes - TABLE_ONE_GOAL_MINUTES:.1f} minutes**"
    )
    return f"{goal}: {minutes:.1f} minutes{wall}: {verdict}."


def timing(runs: pd.DataFrame) -> list[str]:
    timings = [sweep_timing(sweep, rows) for sweep, rows in per_sweep(runs)]
    lines = [
        "| sweep | grid | worker-minutes | wall minutes | worker-minutes / "
        f"{REPORT_WORKERS} workers | worker-minutes per algorithm |",
        "|---|---|---|---|---|---|",
        *(_timing_row(t) for t in timings),
    ]
    head = [
        "## Timing",
        "",
        "Per sweep, labelled by its runs' grid tags. Worker-minutes: the sum of the succeeded "
        "runs' wall_time_s, every run the sweep executed (a baseline that two sweeps plan ran in "
        "each and counts in each). Wall minutes: from the sweep's first created_at to its last "
        "finished_at, including any time the sweep waited (interrupted, sharing the machine). "
        f"Worker-minutes / {REPORT_WORKERS} workers: the wall time the sweep needs on "
        f"{REPORT_WORKERS} workers with nothing else on the machine.",
        "",
    ]
    if not timings:
        return [*head, "No runs.", ""]
    by_grid: dict[str, list[SweepTiming]] = {}
    for t in timings:
        by_grid.setdefault(t.grid, []).append(t)
    reruns = [
        line
        for same in by_grid.values()
        if len(same) > 1
        for line in rerun_comparison(same[-2], same[-1])
    ]
    table_one = by_grid.get(GRID_LABELS[TABLE_ONE_TAG], [])
    goal = [table_one_timing_goal(table_one[-1]), ""] if table_one else []
    return [*head, *lines, "", *reruns, *goal]

"""The goal lines of the best learned configuration, each judged: met, not met (by how
much) or not measured."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from worker.config.grids import (
    TABLE_ONE_LEARNERS,
    TRADEOFF_RHO_C,
    TRADEOFF_TAG,
)
from worker.report.aggregation import (
    CellStats,
    LearnerCell,
    ReportData,
    RobustResult,
    cell_stats,
    compare_on,
    display_name,
    set_episodes,
)
from worker.report.formatting import counted, interval_text
from worker.report.methods import GOAL_SEEDS, TRADEOFF_CURVE_RHO_C, TRADEOFF_MIN_RHO_C, has_tag
from worker.report.stats import PairedDifference
from worker.sink import (
    MODEL_BEST,
    SET_TEST,
)


@dataclass(frozen=True)
class Verdict:
    """A goal line judged: met (True), not met (False, ``by`` how much) or not measured (None)."""

    goal: str
    met: bool | None
    detail: str  # the numbers, or why it is not measured
    by: str = ""
    # " — provisional (...)" when the line's own runs are incomplete (the trade-off curve's
    # points with fewer than GOAL_SEEDS seeds), whatever the configuration's seed count
    provisional: str = ""

    def line(self, provisional: str = "") -> str:
        if self.met is None:
            return f"- {self.goal}: not measured: {self.detail}"
        status = "met" if self.met else f"not met: by {self.by}"
        return f"- {self.goal}: {status} ({self.detail}){provisional}{self.provisional}"


def band_verdict(stats: CellStats) -> Verdict:
    """No test episode of the configuration (seeds x test starts) leaves the band."""
    _, off_path, left_band = stats.outcomes
    detail = (
        f"{left_band} of {stats.episodes} test episodes left the band, {off_path} off_path "
        f"({stats.seeds} seeds x test starts)"
    )
    episodes = "episode" if left_band == 1 else "episodes"
    return Verdict(
        "no test episode leaves the band", left_band == 0, detail, f"{left_band} {episodes}"
    )


def _difference_text(d: PairedDifference) -> str:
    return (
        f"mean paired difference {d.mean:+.4f}, 95% interval {interval_text(d)}, "
        f"{d.n_seeds} seeds x {d.n_starts} test starts"
    )


def cheaper_verdict(goal: str, difference: PairedDifference | None) -> Verdict:
    """Met when the paired 95% interval (learner - baseline) lies below 0; missed by the
    interval's upper end otherwise."""
    if difference is None:
        return Verdict(goal, None, "no test episodes of the baseline or of the learner here")
    met = difference.high < 0.0
    detail = _difference_text(difference)
    if not met:
        detail = f"the interval's upper end must be below 0; {detail}"
    return Verdict(goal, met, detail, f"{difference.high:+.4f}")


def no_worse_verdict(goal: str, difference: PairedDifference | None) -> Verdict:
    """Met when the mean paired difference (learner - baseline) is <= 0; missed by it otherwise."""
    if difference is None:
        return Verdict(goal, None, "no test episodes of the baseline or of the learner here")
    return Verdict(
        goal, difference.mean <= 0.0, _difference_text(difference), f"{difference.mean:+.4f}"
    )


TRADEOFF_GOAL = (
    f"the learned configuration's (A_f, E_mpc) points lie on or below the periodic front at "
    f"every rho_c >= {TRADEOFF_MIN_RHO_C:g}"
)


def periodic_front(data: ReportData) -> tuple[np.ndarray, np.ndarray]:
    """(A_f, E_mpc) of every fixed period (mean test-start summary over its runs), by A_f."""
    periodic = data.grid[data.grid["algorithm"] == "periodic"]
    points = periodic.groupby("method")[["A_f", "E_mpc"]].mean().dropna().sort_values("A_f")
    return points["A_f"].to_numpy(dtype=float), points["E_mpc"].to_numpy(dtype=float)


def tradeoff_verdict(data: ReportData, method: str) -> Verdict:
    """The trade-off goal line for the learned configuration ``method``.

    The curve's points are every succeeded run of that method at ``TRADEOFF_CURVE_RHO_C``: the
    robust grid's runs at its rho_c and the trade-off grid's (``empc reproduce --grid tradeoff
    --config <best_trigger JSON>``, runs tagged ``tradeoff``) at the others; each rho_c gives a
    point, the selected model's mean test-start A_f and E_mpc over its seeds (``best_A_f``,
    ``best_E_mpc``). A point is on or below the periodic front (periods k1..k8, linear between
    neighbouring periods, the end values beyond them) when its E_mpc is at most the front's at
    its A_f. Without the trade-off sweep, or with a point missing: not measured; for a
    configuration the sweep was not run for, the verdict names the one it was run for.
    """
    done = data.done
    tagged = has_tag(done, TRADEOFF_TAG)
    of_method = done[(done["method"] == method) & done["rho_c"].isin(TRADEOFF_CURVE_RHO_C)]
    if not (tagged & (done["method"] == method)).any():
        learned = done["algorithm"].isin(TABLE_ONE_LEARNERS)  # its baselines are tagged too
        swept = sorted(set(done.loc[tagged & learned, "method"]))
        if swept:
            # One curve answers the goal line: the sweep of the configuration it was run for.
            return Verdict(
                TRADEOFF_GOAL,
                None,
                "this configuration has no trade-off sweep of its own; the sweep was run for "
                + ", ".join(f"`{other}`" for other in swept)
                + "; that configuration's section gives this line's verdict",
            )
        return Verdict(
            TRADEOFF_GOAL,
            None,
            f"no runs tagged {TRADEOFF_TAG!r} of this configuration: the trade-off sweep (`empc "
            "reproduce --grid tradeoff --config` with this configuration's best_trigger JSON, "
            f"rho_c {', '.join(f'{r:g}' for r in TRADEOFF_RHO_C)}) has not been run",
        )
    missing = sorted(set(TRADEOFF_CURVE_RHO_C) - set(of_method["rho_c"]))
    if missing:
        return Verdict(
            TRADEOFF_GOAL,
            None,
            f"the curve lacks rho_c {', '.join(f'{r:g}' for r in missing)} "
            f"({len(TRADEOFF_CURVE_RHO_C) - len(missing)} of {len(TRADEOFF_CURVE_RHO_C)} points)",
        )
    runs = of_method
    front_a_f, front_e_mpc = periodic_front(data)
    if len(front_a_f) < 2:
        return Verdict(TRADEOFF_GOAL, None, "fewer than two fixed periods to draw the front")
    points = runs.groupby("rho_c")[["best_A_f", "best_E_mpc"]].mean().dropna()
    if points.empty:
        return Verdict(TRADEOFF_GOAL, None, "the tradeoff runs have no selected-model summary")
    excess = {
        float(rho_c): float(row["best_E_mpc"] - np.interp(row["best_A_f"], front_a_f, front_e_mpc))
        for rho_c, row in points.iterrows()
    }
    worst = max(excess, key=lambda r: excess[r])
    seeds = {float(rho_c): int(n) for rho_c, n in runs.groupby("rho_c")["seed"].nunique().items()}
    detail = "; ".join(
        f"rho_c={rho_c:g}: A_f {points.loc[rho_c, 'best_A_f']:.3f}, "
        f"E_mpc {points.loc[rho_c, 'best_E_mpc']:.4f} ({value:+.4f} from the front, "
        f"{counted(seeds.get(rho_c, 0), 'seed')})"
        for rho_c, value in excess.items()
    )
    short = [f"rho_c={r:g}: {n} of {GOAL_SEEDS}" for r, n in seeds.items() if n < GOAL_SEEDS]
    return Verdict(
        TRADEOFF_GOAL,
        excess[worst] <= 0.0,
        detail,
        f"{excess[worst]:+.4f} E_mpc above the front at rho_c={worst:g}",
        f" — provisional (seeds {', '.join(short)})" if short else "",
    )


def goal_verdicts(data: ReportData, result: RobustResult) -> list[Verdict]:
    """The verdict on each goal line for ``result.best`` (its selected model, test starts)."""
    best, calibration = result.best, result.calibration
    if best is None:
        return []
    stats = cell_stats(data, best.run_ids, MODEL_BEST)
    rows = set_episodes(data, SET_TEST, result.rho_c)

    def against(baseline: str | None) -> PairedDifference | None:
        return (
            None if baseline is None else compare_on(data, rows, best.method, MODEL_BEST, baseline)
        )

    def named(what: str, baseline: str | None, chosen: bool = True) -> str:
        if baseline is None:
            return what
        how = "chosen on validation: " if chosen else ""
        return f"{what} ({how}{display_name(data, baseline)})"

    verdicts = [
        band_verdict(stats)
        if stats is not None
        else Verdict("no test episode leaves the band", None, "no test episodes")
    ]
    verdicts.append(
        cheaper_verdict(
            named("mean test cost lower than always-triggering", calibration.always, False)
            + ", paired 95% interval below 0",
            against(calibration.always),
        )
    )
    verdicts.append(
        cheaper_verdict(
            named("mean test cost lower than the best fixed period", calibration.periodic)
            + ", paired 95% interval below 0",
            against(calibration.periodic),
        )
    )
    verdicts.append(
        no_worse_verdict(
            named("cost no worse than the calibrated guarded threshold rule", calibration.guarded)
            + ", mean paired difference <= 0",
            against(calibration.guarded),
        )
    )
    verdicts.append(tradeoff_verdict(data, best.method))
    return verdicts


def provisional_mark(cell: LearnerCell) -> str:
    """ " -- provisional (k of 5 seeds)" for a configuration with fewer than 5 seeds."""
    if len(cell.seeds) >= GOAL_SEEDS:
        return ""
    return f" — provisional ({len(cell.seeds)} of {GOAL_SEEDS} seeds)"

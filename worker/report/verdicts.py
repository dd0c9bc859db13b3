"""The goal lines of the best learned configuration, each judged: met, not met (by how
much) or not measured."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from worker.config.grids.planning import TABLE_ONE_LEARNERS
from worker.config.grids.robust import ROBUST_GUARD
from worker.config.grids.tradeoff import TRADEOFF_RHO_C, TRADEOFF_TAG
from worker.config.sink import (
    MODEL_BEST,
    SET_TEST,
)
from worker.report.aggregation import (
    Calibration,
    CellStats,
    LearnerCell,
    ReportData,
    RobustResult,
    as_rule,
    calibrate,
    cell_stats,
    display_name,
    guard_only_rule,
    paired_arrays,
    set_episodes,
)
from worker.report.formatting import counted, interval_text, signed
from worker.report.methods import (
    ARM_SAFE,
    GOAL_SEEDS,
    TRADEOFF_CURVE_RHO_C,
    TRADEOFF_MIN_RHO_C,
    has_tag,
)
from worker.report.stats import BEATS, LOSES, PairedDifference, paired_bootstrap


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
    """No test episode of the configuration (runs x test starts) leaves the band."""
    _, off_path, left_band = stats.outcomes
    detail = (
        f"{left_band} of {stats.episodes} test episodes left the band, {off_path} off_path "
        f"({stats.seeds} runs x test starts)"
    )
    episodes = "episode" if left_band == 1 else "episodes"
    return Verdict(
        "no test episode leaves the band", left_band == 0, detail, f"{left_band} {episodes}"
    )


def level_text(confidence: float) -> str:
    """ "95%", "99.58%": an interval's level."""
    return f"{100.0 * confidence:.4g}%"


def verdict_phrase(word: str, name: str) -> str:
    """ "beats X", "ties X", "loses to X"."""
    return f"loses to {name}" if word == LOSES else f"{word} {name}"


def difference_text(d: PairedDifference) -> str:
    return (
        f"mean paired difference {signed(d.mean)}, {level_text(d.confidence)} interval "
        f"{interval_text(d)}, {d.n_seeds} runs x {d.n_starts} test starts"
    )


@dataclass(frozen=True)
class RuleComparison:
    """A learner's model against one rule, paired by test start (difference = learner - rule).

    ``families``: every baseline family whose rule chosen on validation starts this is (periodic
    k1 is always-triggering: one comparison stands for both); ``best``: it is the best
    calibrated rule over every family. ``pair`` keeps the paired costs, so that an interval at
    another level (``summary``'s Holm adjustment) uses the same resamples.
    """

    rule: str  # method label
    name: str  # display name
    families: tuple[str, ...]
    best: bool
    difference: PairedDifference
    pair: tuple[np.ndarray, np.ndarray] = field(compare=False, repr=False)

    @property
    def roles(self) -> str:
        """ "the always and fixed period rule; the best rule over every family"."""
        text = f"the {' and '.join(self.families)} rule"
        return text + ("; the best rule over every family" if self.best else "")

    def at(self, confidence: float) -> PairedDifference:
        """The same paired difference with its interval at ``confidence``."""
        return paired_bootstrap(*self.pair, confidence=confidence)


def rule_families(data: ReportData, calibration: Calibration) -> dict[str, list[str]]:
    """rule label -> the families it was chosen for; periodic k1 is folded into always."""
    found: dict[str, list[str]] = {}
    for family, rule in calibration.rules:
        found.setdefault(as_rule(data, calibration, rule), []).append(family)
    return found


def compare_rule(
    data: ReportData, rho_c: float, method: str, model: str, rule: str, families: Sequence[str]
) -> RuleComparison | None:
    """``method``'s ``model`` against ``rule`` on the test starts (None without shared starts)."""
    pair = paired_arrays(set_episodes(data, SET_TEST, rho_c), method, model, rule)
    if pair is None:
        return None
    calibration = calibrate(data, rho_c)
    best = calibration.best_rule
    return RuleComparison(
        rule,
        display_name(data, rule),
        tuple(families),
        best is not None and rule == as_rule(data, calibration, best),
        paired_bootstrap(*pair),
        pair,
    )


def rule_comparisons(
    data: ReportData, calibration: Calibration, method: str, model: str
) -> list[RuleComparison]:
    """``method``'s ``model`` against every family's rule chosen on validation starts, each
    distinct rule once (in family order: always, fixed period, each threshold variant)."""
    found = (
        compare_rule(data, calibration.rho_c, method, model, rule, families)
        for rule, families in rule_families(data, calibration).items()
    )
    return [c for c in found if c is not None]


def learned_contribution(
    data: ReportData, rho_c: float, method: str, model: str
) -> RuleComparison | None:
    """A guarded (safe-arm) learner against its guard alone: the guarded threshold rule with
    the guard's own settings, a policy that never asks for a solve the guard does not force.
    None for an unguarded learner or where that rule has no runs at ``rho_c``."""
    rule = guard_alone(data)
    if data.methods[method].arm != ARM_SAFE or rule is None:
        return None
    return compare_rule(data, rho_c, method, model, rule, (GUARD_ALONE,))


def guard_alone(data: ReportData) -> str | None:
    """The safe arm's guard alone as a rule (``guard_only_rule`` of ``ROBUST_GUARD``)."""
    guard = ROBUST_GUARD
    if guard.max_steps_since_event is None or guard.max_tracking_error_m is None:
        return None
    return guard_only_rule(data, guard.max_steps_since_event, guard.max_tracking_error_m)


GUARD_ALONE = "guard alone"


def rule_verdict(comparison: RuleComparison | None) -> Verdict:
    """Met when the learner beats the best calibrated rule over every family: its paired
    interval lies below 0."""
    goal = "beats the best calibrated rule over every family"
    if comparison is None:
        return Verdict(goal, None, "no test episodes of the rules or of the learner here")
    d = comparison.difference
    goal += f" ({comparison.name}, {comparison.roles.removesuffix(BEST_SUFFIX)})"
    return Verdict(
        goal,
        d.word == BEATS,
        f"{d.word}: {difference_text(d)}",
        f"the interval's upper end {signed(d.high)}",
    )


BEST_SUFFIX = "; the best rule over every family"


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


def best_rule_comparison(
    data: ReportData, result: RobustResult
) -> tuple[RuleComparison | None, list[RuleComparison]]:
    """``result.best``'s selected model against every family's rule: (the comparison with the
    best rule over every family, every distinct comparison)."""
    if result.best is None:
        return None, []
    found = rule_comparisons(data, result.calibration, result.best.method, MODEL_BEST)
    return next((c for c in found if c.best), None), found


def goal_verdicts(data: ReportData, result: RobustResult) -> list[Verdict]:
    """The verdict on each goal line for ``result.best`` (its selected model, test starts): no
    episode leaves the band, it beats the best calibrated rule over every family, the
    trade-off curve."""
    best = result.best
    if best is None:
        return []
    stats = cell_stats(data, best.run_ids, MODEL_BEST)
    band = (
        band_verdict(stats)
        if stats is not None
        else Verdict("no test episode leaves the band", None, "no test episodes")
    )
    return [
        band,
        rule_verdict(best_rule_comparison(data, result)[0]),
        tradeoff_verdict(data, best.method),
    ]


def provisional_mark(cell: LearnerCell) -> str:
    """ " -- provisional (k of 5 seeds)" for a configuration with fewer than 5 seeds."""
    if cell.seed_count >= GOAL_SEEDS:
        return ""
    return f" — provisional ({cell.seed_count} of {GOAL_SEEDS} seeds)"

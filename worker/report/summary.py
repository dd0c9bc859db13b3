""" "In short": the headline per rho_c, every sentence read off the tables and verdicts."""

from __future__ import annotations

from collections.abc import Sequence

from worker.report.aggregation import (
    Calibration,
    Comparison,
    PolicyStats,
    ReportData,
    RobustResult,
    policies_at,
)
from worker.report.formatting import interval_text, num
from worker.report.methods import GOAL_SEEDS
from worker.report.verdicts import TRADEOFF_GOAL, goal_verdicts
from worker.sink import (
    MODEL_BEST,
    MODEL_FINAL,
    SET_TEST,
)


def _in_short_line(
    rho_c: float, policies: Sequence[PolicyStats], found: Sequence[Comparison]
) -> str:
    overall = min(policies, key=lambda p: p.cost.mean)
    text = f"- **rho_c = {rho_c:g}**: lowest test cost {overall.name} ({num(overall.cost.mean)})"
    learners = [p for p in policies if p.learner]
    if not learners:
        return text + "; no learner runs."
    best = min(learners, key=lambda p: p.cost.mean)
    text += f"; best learner {best.name} ({num(best.cost.mean)})"
    against = [c for c in found if c.calibrated]
    if not against:
        return text + "; no calibrated baseline to compare with."
    winners = [c for c in against if c.difference.high < 0.0]
    if winners:
        names = ", ".join(f"{c.learner} ({interval_text(c.difference)})" for c in winners)
        return (
            text
            + f"; beats the calibrated baseline {against[0].baseline} with an interval below 0: {names}."
        )
    text += (
        f"; no learner beats the calibrated baseline {against[0].baseline} with an interval below 0"
    )
    missed = next((c for c in against if c.learner == best.name), None)
    if missed is not None:
        d = missed.difference
        side = "costs more on average" if d.mean > 0 else "cheaper on average, not shown"
        text += (
            f"; the best learner misses it by a mean paired difference of {d.mean:+.4f} "
            f"(interval {interval_text(d)}; {side})"
        )
    return text + "."


def _robust_in_short_line(data: ReportData, result: RobustResult) -> str | None:
    """The robust grid's headline at one rho_c: the configuration chosen on validation and how
    many of its goal lines are met (the missed ones with the amount)."""
    if result.best is None:
        return None
    verdicts = goal_verdicts(data, result)
    measured = [v for v in verdicts if v.met is not None]
    missed = [f"{v.goal.split(' (')[0]} (by {v.by})" for v in measured if v.met is False]
    seeds = len(result.best.seeds)
    provisional = f", provisional: {seeds} of {GOAL_SEEDS} seeds" if seeds < GOAL_SEEDS else ""
    text = (
        f"- **Robust grid, rho_c = {result.rho_c:g}**: the configuration chosen on validation "
        f"starts is {result.best.name}; it meets {sum(bool(v.met) for v in measured)} of "
        f"{len(measured)} measured goal lines{provisional}"
    )
    if missed:
        text += "; not met: " + "; ".join(missed)
    # Only the trade-off line has runs of its own (the trade-off sweep's seeds).
    pending = [v for v in measured if v.provisional and v.goal == TRADEOFF_GOAL]
    if pending and not provisional:
        text += "; the trade-off curve is provisional" + pending[0].provisional.removeprefix(
            " — provisional"
        )
    unmeasured = len(verdicts) - len(measured)
    if unmeasured:
        text += f"; {unmeasured} not measured yet (see the robust grid section)"
    return text + "."


def in_short(
    data: ReportData,
    calibrations: Sequence[Calibration],
    found: Sequence[Comparison],
    robust: Sequence[RobustResult] = (),
) -> list[str]:
    lines = []
    for calibration in calibrations:
        policies = policies_at(data, calibration, SET_TEST, False, (MODEL_FINAL, MODEL_BEST))
        if policies:
            at_rho = [c for c in found if c.rho_c == calibration.rho_c]
            lines.append(_in_short_line(calibration.rho_c, policies, at_rho))
    lines += [line for result in robust if (line := _robust_in_short_line(data, result))]
    head = [
        "## In short",
        "",
        "Per rho_c, on the test starts: the lowest mean cost among the Table I grid's learners "
        "(the paper's observation; final and selected models) and the baselines of the tables "
        "below, the best of those learners, and whether any is cheaper than the calibrated "
        "baseline (fixed period or threshold, chosen on validation starts) with a paired 95% "
        "interval below 0. Then, where the robust grid has run, its configuration chosen on "
        "validation starts and how many goal lines it meets.",
        "",
    ]
    return [*head, *(lines or ["No runs."]), ""]

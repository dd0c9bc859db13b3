""" "In short": the headline per rho_c, every sentence read off the tables and verdicts.

Its claims (each learner-vs-rule verdict it states) form one family: their intervals are
Holm-adjusted together (``stats.holm``), so that the words hold at family-wise 95%.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from worker.config.sink import (
    MODEL_BEST,
    MODEL_FINAL,
    SET_TEST,
)
from worker.report.aggregation import (
    Calibration,
    Comparison,
    PolicyStats,
    ReportData,
    RobustResult,
    policies_at,
)
from worker.report.formatting import interval_text, num, signed
from worker.report.methods import GOAL_SEEDS
from worker.report.stats import BEATS, PairedDifference, holm, paired_bootstrap
from worker.report.verdicts import (
    TRADEOFF_GOAL,
    best_rule_comparison,
    goal_verdicts,
    learned_contribution,
    level_text,
    verdict_phrase,
)


@dataclass
class Claims:
    """The paired differences "In short" states, in the order stated; ``adjusted`` fills in
    once every claim is known (``adjust``)."""

    pairs: list[tuple[np.ndarray, np.ndarray]]
    differences: list[PairedDifference]
    adjusted: list[PairedDifference]

    def add(self, pair: tuple[np.ndarray, np.ndarray] | None, d: PairedDifference) -> int:
        if pair is None:
            raise ValueError("pair: a claim needs its paired costs")
        self.pairs.append(pair)
        self.differences.append(d)
        return len(self.pairs) - 1

    def adjust(self) -> None:
        steps = holm([d.p_value for d in self.differences])
        self.adjusted = [
            paired_bootstrap(*pair, confidence=step.confidence)
            for pair, step in zip(self.pairs, steps, strict=True)
        ]

    def verdict(self, index: int, name: str) -> str:
        """ "loses to X (mean paired difference +0.0160, Holm-adjusted 99.6% interval [..])"."""
        d = self.adjusted[index]
        return (
            f"{verdict_phrase(d.word, name)} (mean paired difference {signed(d.mean)}, Holm-adjusted "
            f"{level_text(d.confidence)} interval {interval_text(d)})"
        )


# A line is text and, for its claims, functions that write them once they are adjusted.
Piece = str | Callable[["Claims"], str]


def _in_short_line(
    rho_c: float, policies: Sequence[PolicyStats], found: Sequence[Comparison], claims: Claims
) -> list[Piece]:
    """The Table I line at ``rho_c`` as text pieces and (format, claim indices) to fill in."""
    overall = min(policies, key=lambda p: p.cost.mean)
    text = f"- **rho_c = {rho_c:g}**: lowest test cost {overall.name} ({num(overall.cost.mean)})"
    learners = [p for p in policies if p.learner]
    if not learners:
        return [text + "; no learner runs."]
    best = min(learners, key=lambda p: p.cost.mean)
    text += f"; best learner {best.name} ({num(best.cost.mean)})"
    calibrated = [c for c in found if c.calibrated]
    if not calibrated:
        return [text + "; no calibrated baseline to compare with."]
    baseline = calibrated[0].baseline
    winners = [c for c in calibrated if c.difference.word == BEATS]
    if winners:
        text += f"; against the calibrated baseline {baseline}, at 95% per comparison: "
        text += ", ".join(f"{c.learner} beats it" for c in winners)
        indices = [claims.add(c.pair, c.difference) for c in winners]
        adjusted = [(c.learner, i) for c, i in zip(winners, indices, strict=True)]
        return [
            text,
            lambda done: (
                "; with the Holm adjustment: "
                + ", ".join(f"{name} {done.verdict(i, 'it')}" for name, i in adjusted)
            ),
            ".",
        ]
    text += f"; no learner beats the calibrated baseline {baseline} (95% intervals)"
    missed = next((c for c in calibrated if c.learner == best.name), None)
    if missed is None:
        return [text + "."]
    index = claims.add(missed.pair, missed.difference)
    return [text, lambda done: f"; the best learner {done.verdict(index, 'it')}", "."]


def _robust_in_short_line(
    data: ReportData, result: RobustResult, claims: Claims
) -> list[Piece] | None:
    """The robust grid's headline at one rho_c: the configuration chosen on validation, its
    goal lines met, and its verdict against every family's rule and against its guard alone."""
    if result.best is None:
        return None
    verdicts = goal_verdicts(data, result)
    measured = [v for v in verdicts if v.met is not None]
    missed = [f"{v.goal.split(' (')[0]} (by {v.by})" for v in measured if v.met is False]
    seeds = result.best.seed_count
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
    pieces: list[Piece] = [text]
    _, comparisons = best_rule_comparison(data, result)
    if comparisons:
        named = [
            (
                f"{c.name}{', the best rule over every family' if c.best else ''}",
                claims.add(c.pair, c.difference),
            )
            for c in comparisons
        ]
        pieces.append(
            lambda done: (
                ". Its selected model against each family's rule chosen on validation "
                "starts, each distinct rule once: "
                + "; ".join(done.verdict(i, name) for name, i in named)
            )
        )
    contribution = learned_contribution(data, result.rho_c, result.best.method, MODEL_BEST)
    if contribution is not None:
        index = claims.add(contribution.pair, contribution.difference)
        name = f"the guard alone, {contribution.name}"
        pieces.append(lambda done: f". Learned contribution: it {done.verdict(index, name)}")
    return [*pieces, "."]


def _fill(pieces: Sequence[Piece], claims: Claims) -> str:
    return "".join(piece if isinstance(piece, str) else piece(claims) for piece in pieces)


def in_short(
    data: ReportData,
    calibrations: Sequence[Calibration],
    found: Sequence[Comparison],
    robust: Sequence[RobustResult] = (),
) -> list[str]:
    claims = Claims([], [], [])
    pending: list[list[Piece]] = []
    for calibration in calibrations:
        policies = policies_at(data, calibration, SET_TEST, False, (MODEL_FINAL, MODEL_BEST))
        if policies:
            at_rho = [c for c in found if c.rho_c == calibration.rho_c]
            pending.append(_in_short_line(calibration.rho_c, policies, at_rho, claims))
    for result in robust:
        line = _robust_in_short_line(data, result, claims)
        if line is not None:
            pending.append(line)
    if claims.pairs:
        claims.adjust()
    lines = [_fill(pieces, claims) for pieces in pending]
    head = [
        "## In short",
        "",
        "Per rho_c, on the test starts: the lowest mean cost among the Table I grid's learners "
        "(the paper's observation; final and selected models) and the baselines of the tables "
        "below, the best of those learners, and whether any beats the calibrated baseline "
        "(fixed period or threshold, chosen on validation starts). Then, where the robust grid "
        "has run, its configuration chosen on validation starts, how many goal lines it meets, "
        "its verdict against each baseline family's rule chosen on validation starts (always, "
        "the best fixed period, the best threshold of each variant; a rule that is the best of "
        "several families once) and its learned contribution (against the guard alone). A "
        "verdict is a word from the paired interval of learner - rule: *beats* (upper end below "
        "0), *ties* (contains 0), *loses* (lower end above 0). The verdicts stated here are one "
        f"family of {len(claims.pairs)} claims, their intervals Holm-adjusted together "
        "(family-wise 95%: each interval at the level Holm's step-down procedure tests that "
        "claim at); the tables below give every interval at 95%.",
        "",
    ]
    return [*head, *(lines or ["No runs."]), ""]

"""The headroom grid's section (issue 29): per rho_c the oracle, the nominal lookahead and the
best calibrated rule, the headroom (rule - oracle) and each learner's share of it, and the
distance to the goal lines.

The lookaheads are bounds, never rules: every simulated solve of their rollouts is computation
rho_c does not charge. So they stand beside the rules, outside the "best calibrated rule" family
(``Calibration.rules`` holds only the Table I and robust grids' baselines) and outside the
learners. The plant lookahead is clairvoyant (the oracle); the nominal one is what a trigger
with unlimited computation and the controller's own model achieves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from worker.config.grids.headroom import (
    DEPLOYABLE_LOOKAHEAD_TAG,
    HEADROOM_RHO_C,
    IMITATION_TAG,
    ORACLE_TAG,
)
from worker.config.sink import MODEL_BEST, MODEL_FINAL, SET_TEST, SET_VALIDATION
from worker.report.aggregation import (
    Calibration,
    ReportData,
    RobustResult,
    calibrate,
    display_name,
    replicate_text,
    set_episodes,
)
from worker.report.formatting import interval_text, num, signed
from worker.report.methods import MODEL_LABELS, has_tag
from worker.report.stats import (
    BEATS,
    TIES,
    PairedDifference,
    ShareCaptured,
    paired_bootstrap,
    share_bootstrap,
)
from worker.report.verdicts import verdict_phrase

# The goal lines of issue 29 ("The goal").
GOAL_BEATS_RHO_C = 0.01  # beats the best rule, captures >= GOAL_SHARE, never leaves the band
GOAL_SHARE = 0.5
GOAL_TIES_RHO_C = 0.001  # ties or beats, the interval's upper end <= GOAL_TIE_MARGIN x rule cost
GOAL_TIE_MARGIN = 0.005


@dataclass(frozen=True)
class LearnerHeadroom:
    """A learner's model at one rho_c against the best rule and the oracle, paired by start."""

    name: str
    count: str  # seeds (x replicates)
    validation: float  # mean validation-start cost of the model over its runs (the choice)
    cost: float  # mean test cost
    left_band: int
    episodes: int
    against_rule: PairedDifference  # learner - rule
    against_oracle: PairedDifference  # learner - oracle
    share: ShareCaptured


@dataclass(frozen=True)
class Headroom:
    """One rho_c of the headroom grid."""

    rho_c: float
    rule: str  # display name of the best calibrated rule over every family
    rule_cost: float
    oracle_cost: float
    nominal_cost: float  # NaN without a nominal lookahead run
    headroom: PairedDifference  # rule - oracle
    learners: tuple[LearnerHeadroom, ...]


def _bound_rows(data: ReportData, tag: str, rho_c: float) -> pd.DataFrame:
    """Test-start episodes of the lookahead runs tagged ``tag`` at ``rho_c``."""
    e = data.other_episodes
    if e.empty:
        return e
    chosen = has_tag(e, tag) & np.isclose(e["rho_c"], rho_c)
    return e[chosen & (e["set"] == SET_TEST) & (e["model"] == MODEL_FINAL)]


def has_oracle(data: ReportData) -> bool:
    """Whether the export holds a headroom sweep's oracle run."""
    e = data.other_episodes
    return not e.empty and bool(has_tag(e, ORACLE_TAG).any())


def bound_point(data: ReportData, rho_c: float) -> tuple[float, float] | None:
    """(mean A_f, mean E_mpc) of the oracle's test episodes at ``rho_c`` (the figure)."""
    rows = _bound_rows(data, ORACLE_TAG, rho_c)
    return (float(rows["A_f"].mean()), float(rows["E_mpc"].mean())) if len(rows) else None


def _per_start(rows: pd.DataFrame) -> pd.DataFrame:
    """runs x start index of test costs."""
    return rows.pivot_table(index="run_id", columns="index", values="cost", aggfunc="mean")


def _aligned(
    learner: pd.DataFrame, rule: pd.DataFrame, oracle: pd.DataFrame
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(runs x starts, per start, per start) costs on the starts all three were scored on."""
    table = _per_start(learner)
    base = rule.groupby("index")["cost"].mean()
    bound = oracle.groupby("index")["cost"].mean()
    common = sorted(
        i for i in table.columns if i in base.index and i in bound.index and table[i].notna().all()
    )
    return (
        table[common].to_numpy(dtype=float),
        base.loc[common].to_numpy(dtype=float),
        bound.loc[common].to_numpy(dtype=float),
    )


def _learner_models(
    data: ReportData, rho_c: float, robust: Sequence[RobustResult]
) -> list[tuple[str, pd.DataFrame]]:
    """(name, episodes of one model) of every learner to measure against the headroom: the
    imitation learner's runs and the robust grid's configuration chosen on validation starts,
    each with its selected model (the final one where no checkpoint was selected)."""
    found: list[tuple[str, pd.DataFrame]] = []
    e = data.other_episodes
    if not e.empty:
        imitation = e[has_tag(e, IMITATION_TAG) & np.isclose(e["rho_c"], rho_c)]
        several = imitation["method"].nunique() > 1  # then each is named by its method label
        for method, rows in imitation.groupby("method"):
            model = MODEL_BEST if (rows["model"] == MODEL_BEST).any() else MODEL_FINAL
            name = f"imitation `{method}`" if several else "imitation"
            found.append((f"{name} ({MODEL_LABELS[model]})", rows[rows["model"] == model]))
    for result in robust:
        if result.best is None or not math.isclose(result.rho_c, rho_c):
            continue
        rows = data.episodes[data.episodes["run_id"].isin(result.best.run_ids)]
        model = MODEL_BEST if (rows["model"] == MODEL_BEST).any() else MODEL_FINAL
        found.append((f"{result.best.name} ({MODEL_LABELS[model]})", rows[rows["model"] == model]))
    return found


def _learner_headroom(
    name: str, rows: pd.DataFrame, rule: pd.DataFrame, oracle: pd.DataFrame
) -> LearnerHeadroom | None:
    test = rows[rows["set"] == SET_TEST]
    if test.empty:
        return None
    costs, base, bound = _aligned(test, rule, oracle)
    if costs.size == 0:
        return None
    validation = rows[rows["set"] == SET_VALIDATION].groupby("run_id")["cost"].mean()
    return LearnerHeadroom(
        name=name,
        count=replicate_text(test),
        validation=float(validation.mean()) if len(validation) else float("nan"),
        cost=float(test["cost"].mean()),
        left_band=int((test["outcome"] == "left_band").sum()),
        episodes=len(test),
        against_rule=paired_bootstrap(costs, base),
        against_oracle=paired_bootstrap(costs, bound),
        share=share_bootstrap(costs, base, bound),
    )


def headroom_at(
    data: ReportData, calibration: Calibration, robust: Sequence[RobustResult]
) -> Headroom | None:
    """The headroom at ``calibration.rho_c``; None without an oracle run or a calibrated rule."""
    rho_c = calibration.rho_c
    oracle = _bound_rows(data, ORACLE_TAG, rho_c)
    best = calibration.best_rule
    if oracle.empty or best is None:
        return None
    tests = set_episodes(data, SET_TEST, rho_c)
    rule = tests[(tests["method"] == best) & (tests["model"] == MODEL_FINAL)]
    rule_per_start = rule.groupby("index")["cost"].mean()
    oracle_per_start = oracle.groupby("index")["cost"].mean()
    common = sorted(set(rule_per_start.index) & set(oracle_per_start.index))
    if not common:
        return None
    nominal = _bound_rows(data, DEPLOYABLE_LOOKAHEAD_TAG, rho_c)
    learners = [
        _learner_headroom(name, rows, rule, oracle)
        for name, rows in _learner_models(data, rho_c, robust)
    ]
    return Headroom(
        rho_c=rho_c,
        rule=display_name(data, best),
        rule_cost=float(rule["cost"].mean()),
        oracle_cost=float(oracle["cost"].mean()),
        nominal_cost=float(nominal["cost"].mean()) if len(nominal) else float("nan"),
        headroom=paired_bootstrap(
            rule_per_start.loc[common].to_numpy(dtype=float)[np.newaxis, :],
            oracle_per_start.loc[common].to_numpy(dtype=float),
        ),
        learners=tuple(found for found in learners if found is not None),
    )


def headroom_results(data: ReportData, robust: Sequence[RobustResult]) -> list[Headroom]:
    """Per rho_c of ``HEADROOM_RHO_C`` with an oracle run; empty without a headroom sweep."""
    if not has_oracle(data):
        return []
    found = (headroom_at(data, calibrate(data, rho_c), robust) for rho_c in HEADROOM_RHO_C)
    return [h for h in found if h is not None]


def share_text(share: ShareCaptured) -> str:
    if not math.isfinite(share.share):
        return "— (no headroom)"
    text = f"{share.share:.2f}"
    if math.isfinite(share.low):
        text += f" [{share.low:.2f}, {share.high:.2f}]"
    return text


def _oracle_flag(learner: LearnerHeadroom) -> str:
    """A learner below the oracle is impossible if the oracle bounds every trigger on the plant
    model; the data say otherwise, so the section says so instead of hiding it."""
    if learner.against_oracle.word != BEATS:
        return ""
    return (
        " **Flag: below the oracle** (interval of learner − oracle below 0): the oracle "
        "(the plant lookahead) is meant as a bound on the plant model; either its passes are "
        "too few to bound this learner or the runs disagree: check them."
    )


def goal_lines(headroom: Headroom) -> list[str]:
    """The goal lines of issue 29 at 0.01 and 0.001 for the learner chosen on validation starts
    (lowest validation cost of its model), each met or not with the distance to it."""
    candidates = [x for x in headroom.learners if math.isfinite(x.validation)]
    if not candidates:
        return []
    chosen = min(candidates, key=lambda x: (x.validation, x.name))
    rule = headroom.rule
    d = chosen.against_rule
    lines: list[str] = []
    if math.isclose(headroom.rho_c, GOAL_BEATS_RHO_C):
        beats = d.word == BEATS
        lines.append(
            f"beats the best calibrated rule {rule}: {'met' if beats else 'not met'} "
            f"({verdict_phrase(d.word, 'it')}; the interval's upper end is {signed(d.high)}, "
            "goal below 0)"
        )
        share = chosen.share.share
        met = math.isfinite(share) and share >= GOAL_SHARE
        distance = f"{share - GOAL_SHARE:+.2f}" if math.isfinite(share) else "—"
        lines.append(
            f"captures at least {GOAL_SHARE:g} of the headroom: {'met' if met else 'not met'} "
            f"(share {share_text(chosen.share)}, {distance} from the goal)"
        )
        lines.append(
            f"no test episode leaves the band: {'met' if chosen.left_band == 0 else 'not met'} "
            f"({chosen.left_band} of {chosen.episodes} left it)"
        )
    elif math.isclose(headroom.rho_c, GOAL_TIES_RHO_C):
        limit = GOAL_TIE_MARGIN * headroom.rule_cost
        met = d.word in (BEATS, TIES) and d.high <= limit
        lines.append(
            f"ties or beats the best calibrated rule {rule} with the interval's upper end at most "
            f"+{100 * GOAL_TIE_MARGIN:g}% of its cost ({signed(limit)}): "
            f"{'met' if met else 'not met'} ({verdict_phrase(d.word, 'it')}; upper end "
            f"{signed(d.high)}, {signed(d.high - limit)} from the limit)"
        )
    if not lines:
        return []
    head = f"- **rho_c = {headroom.rho_c:g}**, the learner chosen on validation starts is {chosen.name}:"
    return [head, *(f"  - {line}" for line in lines)]


def _difference_cell(d: PairedDifference) -> str:
    return f"{signed(d.mean)} {interval_text(d)}"


def headroom_section(found: Sequence[Headroom]) -> list[str]:
    """The section; nothing without a headroom sweep (the report is then unchanged)."""
    if not found:
        return []
    bounds = [
        "| rho_c | best calibrated rule | rule | oracle (plant lookahead: clairvoyant bound) | "
        "nominal lookahead (bound: unlimited computation, the controller's model) | "
        "headroom = rule − oracle [95%] |",
        "|---|---|---|---|---|---|",
    ]
    learners = [
        "| rho_c | learner | runs | test cost | learner − rule [95%] | verdict | "
        "learner − oracle [95%] | share captured [95%] | left the band |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    goals: list[str] = []
    flags: list[str] = []
    for h in found:
        bounds.append(
            f"| {h.rho_c:g} | {h.rule} | {num(h.rule_cost)} | {num(h.oracle_cost)} | "
            f"{num(h.nominal_cost) if math.isfinite(h.nominal_cost) else '—'} | "
            f"{_difference_cell(h.headroom)} |"
        )
        for x in h.learners:
            learners.append(
                f"| {h.rho_c:g} | {x.name} | {x.count} | {num(x.cost)} | "
                f"{_difference_cell(x.against_rule)} | {x.against_rule.word} | "
                f"{_difference_cell(x.against_oracle)} | {share_text(x.share)} | "
                f"{x.left_band} of {x.episodes} |"
            )
            flag = _oracle_flag(x)
            if flag:
                flags.append(f"- rho_c = {h.rho_c:g}, {x.name}:{flag}")
        goals += goal_lines(h)
    text = [
        "## Headroom: the oracle, the nominal lookahead and the learners",
        "",
        "Per rho_c on the test starts: the best calibrated rule over every baseline family "
        "(chosen on validation starts), the oracle and the nominal lookahead. The lookaheads are "
        "**bounds, not rules**: every simulated solve of their rollouts is computation rho_c "
        "does not charge, so they are never the best calibrated rule and never learners. The "
        "**headroom** is the best rule's cost minus the oracle's, paired by test start (95% "
        "bootstrap interval over starts).",
        "",
        *bounds,
        "",
        "Each learner's model (selected where a checkpoint was selected) against the best rule "
        "and the oracle, paired by test start (95% bootstrap intervals over seeds and starts). "
        "**Share captured** = (rule − learner) / (rule − oracle), with the 95% percentile "
        "interval of the ratio over the same bootstrap (seeds, then starts, drawn with "
        "replacement; resamples with no positive headroom left out); — where there is no "
        "headroom.",
        "",
        *(learners if len(learners) > 2 else ["No learner runs."]),
        "",
    ]
    if flags:
        text += [*flags, ""]
    if goals:
        text += ["### Goal lines (issue 29)", "", *goals, ""]
    return text

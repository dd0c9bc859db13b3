"""The robust grid's section: every learner x arm beside the calibrated baselines, the best
learned configuration per rho_c (and its RunConfig written as JSON) and its goal lines."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from worker.config import RunConfig
from worker.config.grids.robust import ROBUST_GUARD
from worker.config.sink import (
    MODEL_BEST,
    MODEL_FINAL,
    SET_TEST,
    SET_VALIDATION,
)
from worker.report.aggregation import (
    FAMILY_ALWAYS,
    CellStats,
    LearnerCell,
    ReportData,
    RobustResult,
    as_rule,
    cell_stats,
    display_name,
    method_run_ids,
    start_count,
)
from worker.report.formatting import interval_text, mean_std, median_iqr, num, relative, signed
from worker.report.loading import BEST_TRIGGER_JSON, RUN_CONFIGS_JSON
from worker.report.methods import GOAL_SEEDS, GUARDED_VARIANT, LABELS, MODEL_LABELS
from worker.report.sections import DEDUPLICATION_RULE
from worker.report.verdicts import (
    GUARD_ALONE,
    RuleComparison,
    best_rule_comparison,
    difference_text,
    goal_verdicts,
    guard_alone,
    learned_contribution,
    provisional_mark,
    rule_families,
    verdict_phrase,
)


def best_trigger_config(data: ReportData, cell: LearnerCell) -> tuple[dict[str, Any] | None, str]:
    """The RunConfig JSON of ``cell``'s seed-0 run (else its lowest seed's), and a note.

    The config comes from run_configs.json; it must belong to that run (same name) and
    validate as a ``RunConfig``; the JSON written is the validated config, every field filled.
    """
    grid = data.grid.set_index("id")
    run_id = cell.run_ids[0]  # in seed order: seed 0 when it exists
    seed = cell.seeds[0]
    entry = data.configs.get(run_id)
    if entry is None or not isinstance(entry.get("config"), dict):
        return None, f"run {run_id} has no config in {RUN_CONFIGS_JSON} (export with --api)"
    if entry.get("name") != grid.loc[run_id, "name"]:
        return None, f"the config of run {run_id} in {RUN_CONFIGS_JSON} is another run's"
    config = RunConfig.model_validate(entry["config"]).model_dump(mode="json")
    note = f"the config of run {run_id}, seed {seed}"
    if seed != 0:
        note += " (no succeeded seed-0 run)"
    return config, note


def write_best_triggers(
    data: ReportData, results: Sequence[RobustResult], directory: Path
) -> dict[float, tuple[Path | None, str]]:
    """Write ``best_trigger_rho_<rho_c>.json`` per rho_c with a best learned configuration;
    rho_c -> (path or None, note). Nothing without safe-arm runs (``results`` empty)."""
    written: dict[float, tuple[Path | None, str]] = {}
    for result in results:
        if result.best is None:
            continue
        config, note = best_trigger_config(data, result.best)
        if config is None:
            written[result.rho_c] = (None, note)
            continue
        path = directory / BEST_TRIGGER_JSON.format(rho_c=result.rho_c)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(config, indent=2, sort_keys=True) + "\n", encoding="utf-8")
        written[result.rho_c] = (path, note)
    return written


def _stats_cells(stats: CellStats | None) -> str:
    if stats is None:
        return "0 | — | — | — | — | — | — | — |"
    ok, off_path, left_band = stats.outcomes
    return (
        f"{stats.count} | {num(stats.validation)} | {mean_std(stats.per_seed)} | "
        f"{median_iqr(stats.pooled)} | {ok}/{off_path}/{left_band} of {stats.episodes} | "
        f"{num(stats.a_f)} | {num(stats.e_mpc)} | {num(stats.guard_solves, 2)} |"
    )


def robust_grid_table(data: ReportData, result: RobustResult) -> list[str]:
    lines = [
        "| policy | arm | model | seeds | validation cost | test cost mean ± std (runs) | "
        "median [IQR] (runs x starts) | outcomes | A_f | E_mpc | guard solves | chosen |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cell in result.cells:
        for model in (MODEL_BEST, MODEL_FINAL):
            best = result.best is not None and cell.method == result.best.method
            chosen = "**best (validation)**" if best and model == MODEL_BEST else ""
            lines.append(
                f"| {LABELS.get(cell.algorithm, cell.algorithm)} | {cell.arm} | "
                f"{MODEL_LABELS[model]} | {_stats_cells(cell_stats(data, cell.run_ids, model))} "
                f"{chosen} |"
            )
    for method, role in _baseline_rows(data, result):
        ids = method_run_ids(data, method, result.rho_c)
        lines.append(
            f"| {display_name(data, method)} | baseline | final | "
            f"{_stats_cells(cell_stats(data, ids, MODEL_FINAL))} {role} |"
        )
    return lines


def _baseline_rows(data: ReportData, result: RobustResult) -> list[tuple[str, str]]:
    """(rule, role) of every family's rule chosen on validation starts, each rule once, then
    the guard alone (the learned contributions' reference)."""
    calibration = result.calibration
    best = calibration.best_rule
    best = None if best is None else as_rule(data, calibration, best)
    roles = {
        rule: "; ".join(
            family if family == FAMILY_ALWAYS else f"best {family}" for family in families
        )
        + ("; **best rule over every family**" if rule == best else "")
        for rule, families in rule_families(data, calibration).items()
    }
    alone = guard_alone(data)
    if alone is not None and method_run_ids(data, alone, result.rho_c):
        roles[alone] = "; ".join(filter(None, [roles.get(alone, ""), GUARD_ALONE]))
    return list(roles.items())


def contribution_table(data: ReportData, result: RobustResult) -> list[str]:
    """Every guarded learner's learned contribution: paired against the guard alone."""
    lines = []
    for cell in result.cells:
        for model in (MODEL_BEST, MODEL_FINAL):
            c = learned_contribution(data, result.rho_c, cell.method, model)
            if c is None:
                continue
            d = c.difference
            lines.append(
                f"| {LABELS.get(cell.algorithm, cell.algorithm)} | {MODEL_LABELS[model]} | "
                f"{d.n_seeds} | {d.word} | {signed(d.mean)} | {interval_text(d)} |"
            )
    alone = guard_alone(data)
    if not lines or alone is None:
        return []
    head = [
        f"Learned contribution of each guarded learner at rho_c = {result.rho_c:g}: paired "
        f"by test start against the guard alone ({display_name(data, alone)}), the "
        "same guard with a policy that never asks for a solve (difference = learner - guard "
        "alone; negative: the learner's own solves make it cheaper).",
        "",
        "| policy | model | runs | verdict | mean d | 95% interval |",
        "|---|---|---|---|---|---|",
    ]
    return [*head, *lines, ""]


def comparison_lines(comparisons: Sequence[RuleComparison]) -> list[str]:
    """One line per distinct rule: the verdict word and the paired difference."""
    return [
        f"- {verdict_phrase(c.difference.word, c.name)} ({c.roles}): "
        f"{difference_text(c.difference)}"
        for c in comparisons
    ]


def _best_paragraph(
    result: RobustResult, written: Mapping[float, tuple[Path | None, str]], output: Path
) -> list[str]:
    best = result.best
    if best is None:
        return ["No learned configuration has a validation cost at this rho_c.", ""]
    text = (
        f"**Best learned configuration** (chosen on validation starts only: the lowest mean "
        f"validation cost of the selected model over its seeds, among the {len(result.cells)} "
        f"learner x arm cells above): **{best.name}** (`{best.method}`), validation cost "
        f"{num(best.validation, 4)} over {best.seed_count} of {GOAL_SEEDS} seeds."
    )
    path, note = written.get(result.rho_c, (None, "not written"))
    if path is None:
        text += f" Its RunConfig is not written: {note}."
    else:
        link = relative(path, output)
        text += (
            f" Its RunConfig ({note}): [`{link}`]({link}); run it with "
            f"`.venv/bin/empc run --config {path} --seed N --json`."
        )
    return [text, ""]


def robust_grid_section(
    data: ReportData,
    results: Sequence[RobustResult],
    written: Mapping[float, tuple[Path | None, str]],
    output: Path,
) -> list[str]:
    """The robust grid's section (nothing without safe-arm runs)."""
    if not results:
        return []
    guard = ROBUST_GUARD
    lines = [
        "## Robust grid: safe arm vs paper arm",
        "",
        "Every learner in two arms at each rho_c of the robust grid. **safe**: the robust "
        "grid's learners (the features observation, normalised; a guard that solves once "
        f"{guard.max_steps_since_event} steps passed without a solve or the tracking error "
        f"exceeds {guard.max_tracking_error_m:g} m; training from randomised starts). "
        "**paper**: the same learners with the paper's observation and no guard, i.e. the "
        "Table I grid's learner runs at the same rho_c (never trained twice). Beside them the "
        "rule of every baseline family chosen on validation starts: always-triggering, the best "
        "fixed period (k1..k8), the best threshold of each variant (the guarded one, "
        f"{GUARDED_VARIANT}, too), each rule once, and the guard alone (the guarded threshold "
        "rule with the guard's own settings: it solves only when the guard would force it). "
        f"{DEDUPLICATION_RULE}",
        "",
        "Per learner x arm and model (*selected*: the checkpoint chosen on validation starts "
        f"during training; *final*: the last weights): seeds; validation cost, the mean over "
        f"seeds x {start_count(data, SET_VALIDATION)} validation starts of that model's cost; "
        "test cost mean "
        "± std over the runs' means and median [IQR] over every episode of runs x "
        f"{start_count(data, SET_TEST)} test starts; outcomes ok/off_path/left_band over those "
        "episodes; "
        "mean A_f, E_mpc and guard-forced solves per test episode (— where not exported).",
        "",
        "The best learned configuration of each rho_c is the cell whose selected model has the "
        "lowest mean validation cost; test starts only score it. Its goal lines, on its selected "
        "model's test episodes: no episode leaves the band; it beats the best calibrated rule "
        "over every family (the family rule with the lowest validation cost), paired by test "
        "start (difference = learner - rule, two-level bootstrap as in the paired differences "
        "above); the trade-off curve. Each reads *met*, *not met: by* the amount missing, or "
        "*not measured* with the reason; *provisional* while the configuration has fewer than "
        f"{GOAL_SEEDS} seeds. Against a rule the verdict is a word from the paired 95% interval: "
        "*beats* (upper end below 0), *ties* (the interval contains 0), *loses* (lower end above "
        "0). A rule chosen for several families (periodic k1 is always-triggering) is one "
        "comparison, listed once with every family it stands for.",
        "",
    ]
    for result in results:
        lines += [f"### rho_c = {result.rho_c:g}", ""]
        if not result.cells:
            lines += ["No learner runs.", ""]
            continue
        lines += [*robust_grid_table(data, result), ""]
        lines += _best_paragraph(result, written, output)
        verdicts = goal_verdicts(data, result)
        if result.best is not None and verdicts:
            mark = provisional_mark(result.best)
            lines += [f"Goal lines for {result.best.name} at rho_c = {result.rho_c:g}:", ""]
            lines += [v.line(mark if v.met is not None else "") for v in verdicts]
            lines.append("")
            _, comparisons = best_rule_comparison(data, result)
            if comparisons:
                lines += [
                    f"{result.best.name} (selected) against each family's rule chosen on "
                    "validation starts, each distinct rule once:",
                    "",
                    *comparison_lines(comparisons),
                    "",
                ]
        lines += contribution_table(data, result)
    return lines

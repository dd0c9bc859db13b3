"""The Markdown sections of the Table I grid: completeness, protocol, Table I, the robust
protocol's tables, the calibration, the paired differences, other runs, how to regenerate."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from worker.config.grids.planning import DEFAULT_GRID_SEEDS, TABLE_ONE_LEARNERS, TABLE_ONE_TAG
from worker.config.grids.table_one import TABLE_ONE_RHO_C
from worker.config.paper import table_one_cell
from worker.config.sink import (
    MODEL_BEST,
    MODEL_FINAL,
    OFF_PATH_E_MPC,
    SET_TEST,
    SET_VALIDATION,
    SET_X0,
)
from worker.report.aggregation import (
    Calibration,
    Comparison,
    ReportData,
    display_name,
    paper_learners,
    per_sweep,
    policies_at,
    set_cost,
    start_count,
    sweep_ids,
)
from worker.report.formatting import (
    claim,
    counted,
    interval_text,
    mean_std,
    median_iqr,
    num,
    outcome_text,
    signed,
)
from worker.report.loading import RESULTS_SUBDIR, SOLVER_BUILD_KEYS
from worker.report.methods import LABELS, SUCCEEDED, UNFINISHED, has_tag
from worker.report.stats import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, summarize
from worker.report.timing import REPORT_WORKERS, TABLE_ONE_GOAL_SEEDS
from worker.runner.machine import machine_info

MACHINE_PACKAGES = (
    "numpy",
    "pandas",
    "matplotlib",
    "casadi",
    "torch",
    "stable-baselines3",
    "sb3-contrib",
    "gymnasium",
)


def machine_line() -> str:
    """CPU model, cores, memory, OS, Python and package versions of this machine."""
    return machine_info(MACHINE_PACKAGES, load=False)


def _seed_range(data: ReportData) -> tuple[int, int]:
    """(min, max) seeds over every learner x rho_c cell of the grid (0 for an empty cell)."""
    learners = paper_learners(data)
    counts = learners.groupby(["algorithm", "rho_c"])["seed"].nunique()
    cells = [int(counts.get((a, r), 0)) for a in TABLE_ONE_LEARNERS for r in TABLE_ONE_RHO_C]
    return min(cells), max(cells)


def _replicate_range(data: ReportData) -> str:
    """ "; runs per seed (replicates): 1..2" where a rerun added replicates, else ""."""
    learners = paper_learners(data)
    per_seed = learners.groupby(["algorithm", "rho_c", "seed"])["id"].nunique()
    if per_seed.empty or int(per_seed.max()) == 1:
        return ""
    return f"; runs per seed (replicates): {int(per_seed.min())}..{int(per_seed.max())}"


def _learner_minutes_per_seed(data: ReportData) -> tuple[float, list[str]]:
    """Worker-minutes of one seed of every learner cell, and the learners never measured: each
    learner's mean wall_time_s over its succeeded runs in the latest Table I sweep that ran it
    (a rerun measures the current code)."""
    runs = data.runs
    learners = runs[
        has_tag(runs, TABLE_ONE_TAG)
        & (runs["status"] == SUCCEEDED)
        & runs["algorithm"].isin(TABLE_ONE_LEARNERS)
    ]
    latest = learners.groupby("algorithm")["sweep_id"].transform("max")
    learners = learners[learners["sweep_id"] == latest]
    per_run = learners.groupby("algorithm")["wall_time_s"].mean()
    measured = [a for a in TABLE_ONE_LEARNERS if a in per_run.index and math.isfinite(per_run[a])]
    seconds = sum(float(per_run[a]) * len(TABLE_ONE_RHO_C) for a in measured)
    return seconds / 60.0, [LABELS[a] for a in TABLE_ONE_LEARNERS if a not in measured]


def _seed_sentence(data: ReportData) -> list[str]:
    low, high = _seed_range(data)
    if high == 0:
        return ["No succeeded learner runs.", ""]
    lines = [
        f"Seeds per learner cell (learner x rho_c): {low}..{high}{_replicate_range(data)}.",
        "",
    ]
    if low >= DEFAULT_GRID_SEEDS:
        return lines
    per_seed, unmeasured = _learner_minutes_per_seed(data)
    grid = data.grid
    baselines = grid[
        ~grid["algorithm"].isin(TABLE_ONE_LEARNERS) & grid["rho_c"].isin(TABLE_ONE_RHO_C)
    ]
    baseline_minutes = float(baselines["wall_time_s"].fillna(0).sum()) / 60.0
    total = DEFAULT_GRID_SEEDS * per_seed + baseline_minutes
    sentence = (
        f"Fewer than {DEFAULT_GRID_SEEDS} seeds in some learner cells, so the spreads over seeds "
        f"rest on few values. Measured: one seed of every learner cell takes {per_seed:.0f} "
        f"worker-minutes (mean wall_time_s per learner run in the latest Table I sweep that ran "
        f"it x {len(TABLE_ONE_RHO_C)} rho_c values, summed over the learners); {DEFAULT_GRID_SEEDS} seeds plus the baselines "
        f"({baseline_minutes:.0f} worker-minutes) would need about "
        f"{total / REPORT_WORKERS / 60:.1f} h of wall clock on {REPORT_WORKERS} workers."
    )
    if unmeasured:
        sentence += f" Not measured (no succeeded run): {', '.join(unmeasured)}."
    return [*lines, sentence, ""]


def completeness(data: ReportData) -> list[str]:
    lines = [
        "## Completeness",
        "",
        "| sweep | runs planned | succeeded | queued or running | failed or cancelled | state |",
        "|---|---|---|---|---|---|",
    ]
    for sweep, rows in per_sweep(data.runs):
        done = int((rows["status"] == SUCCEEDED).sum())
        unfinished = int(rows["status"].isin(UNFINISHED).sum())
        other = len(rows) - done - unfinished
        state = "complete" if done == len(rows) else "**partial**"
        lines.append(f"| {sweep} | {len(rows)} | {done} | {unfinished} | {other} | {state} |")
    if len(lines) == 4:
        return ["## Completeness", "", "No runs.", ""]
    partial = any(state_row.endswith("**partial** |") for state_row in lines[4:])
    lines.append("")
    if partial:
        lines += [
            "**Partial results:** runs that have not succeeded are left out of every table; "
            "cells with fewer seeds than the others are incomplete.",
            "",
        ]
    return [*lines, *_duplicate_sentence(data), *_seed_sentence(data)]


DEDUPLICATION_RULE = (
    "A run name that several grids plan (the calibrated baselines, which the Table I and the "
    "robust grid both plan at rho_c 0.001 and 0.01 with the same config; deterministic) is one "
    "cell: the tables count one succeeded run of it, the one of the lowest sweep id (then the "
    "lowest run id). A sweep that runs a grid again (`empc reproduce --rerun`, on whatever "
    "solver build it ran with) adds replicates: each of its runs is another sample of its "
    'name\'s cell, and cells pool seeds x replicates ("3 x 2": 3 seeds, 2 runs of each).'
)
IDENTICAL_RELATIVE = 1e-9  # replicates' mean test costs closer than this count as identical


def _duplicate_sentence(data: ReportData) -> list[str]:
    succeeded = data.runs[(data.runs["status"] == SUCCEEDED) & (data.runs["name"] != "")]
    kept = data.done[data.done["name"] != ""]
    dropped = len(succeeded) - len(kept)
    replicas = kept[kept["replicate"] > 0]
    if dropped == 0 and replicas.empty:
        return []
    text = f"{DEDUPLICATION_RULE} Left out as duplicates: {dropped} succeeded runs."
    if not replicas.empty:
        sweeps = ", ".join(str(int(s)) for s in sorted(set(replicas["sweep_id"].dropna())))
        learners = replicas["algorithm"].isin(TABLE_ONE_LEARNERS)
        text += (
            f" Replicates: {len(replicas)} runs of sweep {sweeps} are a second run of a name "
            f"({int(learners.sum())} learner runs, {int((~learners).sum())} baseline runs)."
        )
    return [text, "", *_baseline_builds(data), *_later_sweep_sentence(data)]


def _baseline_builds(data: ReportData) -> list[str]:
    """Whether the replicates of each baseline name agree (deterministic on one solver build)."""
    grid = data.grid[~data.grid["algorithm"].isin(TABLE_ONE_LEARNERS)]
    names = grid.groupby("name")["id"].transform("size") > 1
    if not names.any():
        return []
    test = data.episodes[
        (data.episodes["set"] == SET_TEST) & (data.episodes["model"] == MODEL_FINAL)
    ]
    cost = test.groupby("run_id")["cost"].mean()
    replicated = grid[names].assign(test=lambda g: g["id"].map(cost)).dropna(subset=["test"])
    spread = replicated.groupby("name")["test"].agg(["min", "max"])
    relative = (spread["max"] - spread["min"]) / spread["min"].abs()
    differ = relative[relative >= IDENTICAL_RELATIVE]
    text = (
        "Baselines are deterministic on one solver build: of the "
        f"{len(spread)} baseline names with replicates, {len(spread) - len(differ)} give the "
        "same mean test cost in every replicate"
    )
    if len(differ):
        sweeps = replicated[replicated["name"].isin(differ.index)]["sweep_id"].dropna()
        text += (
            f"; {len(differ)} differ, by at most {100 * float(differ.max()):.2f}% (their runs "
            f"are from sweeps {', '.join(str(int(s)) for s in sorted(set(sweeps)))}, which ran "
            "on different solver builds)"
        )
    return [text + ".", ""]


def _later_sweep_sentence(data: ReportData) -> list[str]:
    """Counted runs of a later sweep whose name an earlier sweep planned but never finished
    (a rerun filling a cell the first sweep left open), per sweep."""
    named = data.runs[data.runs["name"] != ""]
    first_sweep = named["sweep_id"].fillna(math.inf).groupby(named["name"]).min()
    kept = data.done[(data.done["name"] != "") & (data.done["replicate"] == 0)]
    later = kept[kept["sweep_id"].fillna(math.inf) > kept["name"].map(first_sweep)]
    if later.empty:
        return []
    counts = later.groupby("sweep_id").size()
    parts = ", ".join(f"{int(n)} from sweep {int(sweep)}" for sweep, n in counts.items())
    return [
        "Counted from a later sweep, because the sweep that first planned their names has no "
        f"succeeded run of them: {parts}.",
        "",
    ]


def protocol(data: ReportData) -> list[str]:
    validation_starts = start_count(data, SET_VALIDATION)
    test_starts = start_count(data, SET_TEST)
    return [
        "## Protocol",
        "",
        f"Every run of the Table I grid is scored on three sets of initial states. **x0**: the "
        f"paper's initial state, Table I as the authors evaluate it (the final model's x0 "
        f"episode). **Validation starts**: {validation_starts} starts, x0 plus Gaussian "
        "noise; they select the learners' checkpoint during training (the *selected* model) and "
        "calibrate the baselines (the period and the threshold setting are chosen per rho_c by "
        "the lowest mean validation cost, `validation_cost`). **Test starts**: "
        f"{test_starts} further starts from a separate seeded stream, only scored, never "
        "used for a choice. Every run sees the same starts (test start i is the same state for "
        "every run), so costs pair across runs by start.",
        "",
        "Actions are chosen with `action_selection = auto`, as the authors' code does: PPO, "
        "PPO+LSTM and SAC sample from their policy (seeded by the run's seed); DDQN, "
        "DDQN+LSTM+PER and LSTDQ act greedily on their Q values. Past the MPC horizon x_bar stays "
        "frozen at the plan's last predicted state, so x_hat - x_bar grows with staleness.",
        "",
        "Cost = -return = E_mpc + rho_c x triggers (plus the divergence penalty of an episode "
        "that leaves the band). Each episode has an outcome: **left_band** = terminated because "
        "the squared tracking error exceeded the band; **off_path** = stayed inside the band "
        f"but E_mpc > {OFF_PATH_E_MPC:g}; **ok** otherwise. A_f = triggers / 100 steps, also "
        "for an episode that ended early. Outcome columns read ok/off_path/left_band of the "
        "episodes counted. Spreads are sample standard deviations (n − 1), never shown for a single value; IQR = [25th, 75th "
        "percentile].",
        "",
        "The results previously in this file were produced under the old protocol (greedy "
        "evaluation of every learner, x_bar rolled forward under the held input past the "
        "horizon, x0 episode only) and are superseded.",
        "",
    ]


def _paper_cells(algorithm: str, rho_c: float) -> str:
    paper = table_one_cell(algorithm, rho_c)
    return " | ".join(num(v) for v in paper) if paper else "— | — | —"


def _action_selection(data: ReportData, method: str, rho_c: float) -> str:
    g = data.grid
    values = g.loc[(g["method"] == method) & np.isclose(g["rho_c"], rho_c), "action_selection"]
    found = sorted({v for v in values if v})
    return ", ".join(found) if found else "—"


def table_one(data: ReportData, calibrations: Sequence[Calibration]) -> list[str]:
    lines = [
        "| rho_c | policy | n | cost mean ± std | median [IQR] | outcomes | A_f | E_mpc | "
        "paper cost | paper A_f | paper E_mpc | actions |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for calibration in calibrations:
        for stats in policies_at(data, calibration, SET_X0, True, (MODEL_FINAL,)):
            algorithm = data.methods[stats.method].algorithm
            lines.append(
                f"| {calibration.rho_c:g} | {stats.name} | {stats.count} | "
                f"{mean_std(stats.cost)} | {median_iqr(stats.cost)} | {outcome_text(stats)} | "
                f"{num(stats.a_f)} | {num(stats.e_mpc)} | "
                f"{_paper_cells(algorithm, calibration.rho_c)} | "
                f"{_action_selection(data, stats.method, calibration.rho_c)} |"
            )
    body = [
        "## Table I under the authors' protocol (x0, final model)",
        "",
        "The final model's x0 episode per run; n = seeds (x replicates), mean ± std and median "
        "[IQR] over runs, outcomes over the x0 episodes. Baselines: always-triggering, and the best period "
        "and threshold setting per rho_c chosen on validation starts (the setting in brackets). "
        "The paper's threshold row stands beside the calibrated threshold.",
        "",
        *lines,
        "",
    ]
    return body if len(lines) > 2 else [*body[:2], "No runs.", ""]


def robust_table(data: ReportData, calibrations: Sequence[Calibration]) -> list[str]:
    lines = [
        "| rho_c | policy | seeds | validation cost | test cost mean ± std (runs) | "
        "median [IQR] | outcomes | A_f | E_mpc |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for calibration in calibrations:
        models = (MODEL_FINAL, MODEL_BEST)
        for stats in policies_at(data, calibration, SET_TEST, False, models):
            validation = set_cost(
                data, SET_VALIDATION, stats.method, stats.model, calibration.rho_c
            )
            lines.append(
                f"| {calibration.rho_c:g} | {stats.name} | {stats.count} | {num(validation)} | "
                f"{mean_std(stats.seed_means)} | {median_iqr(stats.cost)} | "
                f"{outcome_text(stats)} | {num(stats.a_f)} | {num(stats.e_mpc)} |"
            )
    head = [
        "## Robust protocol: validation and test starts",
        "",
        f"Over seeds x {start_count(data, SET_TEST)} test starts: the mean test cost ± the std "
        "of the runs' mean test costs (no ± for a single run: a baseline is one deterministic "
        "run), median [IQR] and outcomes over every test episode; validation cost: the mean over seeds x "
        f"{start_count(data, SET_VALIDATION)} validation starts (— where not exported). *final*: the model at the end of training; "
        "*selected*: the checkpoint with the lowest validation cost during training, scored on "
        "the same test starts. Baselines at the settings chosen on validation starts (below).",
        "",
    ]
    return [
        *head,
        *(lines if len(lines) > 2 else ["No runs."]),
        "",
        *calibration_table(data, calibrations),
    ]


def calibration_table(data: ReportData, calibrations: Sequence[Calibration]) -> list[str]:
    lines = [
        "| rho_c | baseline | validation cost | test cost | chosen |",
        "|---|---|---|---|---|",
    ]
    for calibration in calibrations:
        chosen = {calibration.periodic, calibration.threshold}
        for method, cost in sorted(calibration.validation.items(), key=lambda kv: kv[0]):
            if data.methods[method].algorithm not in ("periodic", "threshold"):
                continue
            marks = ["best of its kind"] if method in chosen else []
            if method == calibration.calibrated:
                marks = ["**calibrated baseline**"]
            if method == calibration.guarded:
                marks.append("best guarded threshold")
            mark = "; ".join(marks)
            lines.append(
                f"| {calibration.rho_c:g} | {display_name(data, method)} | {num(cost)} | "
                f"{num(set_cost(data, SET_TEST, method, MODEL_FINAL, calibration.rho_c))} | {mark} |"
            )
    head = [
        "### Calibration of the baselines (validation starts)",
        "",
        "Each period and threshold setting's final-model mean cost on the validation starts "
        "(`validation_cost`) and, for reference only, on the test starts. The best of each kind "
        "and the calibrated baseline (the better of the two) are chosen by the validation cost, "
        "and so is the best guarded threshold (variant tracking_error_or_steps, among the "
        "thresholds). periodic [k1] triggers at every step, the same policy as always: listed "
        "here as a period (it competes for the best period), and where it is the best period the "
        "tables show it once, as always (k1).",
        "",
    ]
    return [*head, *(lines if len(lines) > 2 else ["No runs."]), ""]


def paired_section(found: Sequence[Comparison]) -> list[str]:
    lines = [
        "| rho_c | learner | against | runs | starts | mean d | 95% interval |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in found:
        d = c.difference
        lines.append(
            f"| {c.rho_c:g} | {c.learner} | {c.baseline} | {d.n_seeds} | {d.n_starts} | "
            f"{signed(d.mean)} | {interval_text(d)} |"
        )
    head = [
        "## Paired differences on the test starts",
        "",
        "For each test start i, d_i = (the learner's mean cost over its seeds on start i) - "
        "(the baseline's cost on start i); mean d over the starts, negative = the learner is "
        f"cheaper. The interval is a two-level bootstrap ({BOOTSTRAP_RESAMPLES:,} resamples: "
        "seeds with replacement, then test starts with replacement; 2.5th and 97.5th "
        f"percentiles; numpy generator seeded with {BOOTSTRAP_SEED}). Against: always-triggering, "
        "and the calibrated baseline of that rho_c (the best period or the best threshold, "
        "whichever has the lower validation cost); once only, against always, where the "
        "calibrated baseline is periodic k1 (the same policy). Each interval and claim here is "
        f"at 95% on its own, not corrected for multiplicity ({len(found)} comparisons); "
        '"In short" states its claims with Holm-adjusted intervals.',
        "",
    ]
    if not found:
        return [*head, "No runs.", ""]
    claims = [f"- {claim(c)}" for c in found]
    return [*head, *lines, "", "### Claims", "", *claims, ""]


def other_runs(data: ReportData) -> list[str]:
    done = data.done[~data.done["method"].isin(data.methods)]
    lines = ["| method | rho_c | runs | summary cost mean ± std |", "|---|---|---|---|"]
    for (method, rho_c), rows in done.groupby(["method", "rho_c"]):
        lines.append(
            f"| {method} | {float(rho_c):g} | {len(rows)} | {mean_std(summarize(rows['cost']))} |"
        )
    head = [
        "## Runs outside the Table I and robust grids",
        "",
        "Succeeded runs of methods neither the Table I nor the robust grid plans (e.g. the "
        "extended grid); their run summary as stored, not part of the tables above.",
        "",
    ]
    return [*head, *(lines if len(lines) > 2 else ["No runs."]), ""]


def regenerate(runs: pd.DataFrame) -> list[str]:
    sweeps = " ".join(f"--sweep {s}" for s in sweep_ids(runs)) or "--sweep 1"
    return [
        "## How to regenerate",
        "",
        "```sh",
        "# the Table I grid (re-running resumes without redoing finished runs)",
        f".venv/bin/empc reproduce --grid table1 --seeds {DEFAULT_GRID_SEEDS} --workers 2",
        "# the Table I grid again from scratch in a sweep of its own (timing a code change)",
        f".venv/bin/empc reproduce --grid table1 --seeds {TABLE_ONE_GOAL_SEEDS} --rerun LABEL "
        "--workers 2",
        "# the robust grid (its safe arm; the paper arm is the Table I grid's learners)",
        f".venv/bin/empc reproduce --grid robust --seeds {DEFAULT_GRID_SEEDS} --workers 2",
        "# the trade-off curve of the best configuration (its other rho_c values)",
        f".venv/bin/empc reproduce --grid tradeoff --config docs/{RESULTS_SUBDIR}/"
        f"best_trigger_rho_0.01.json --seeds {DEFAULT_GRID_SEEDS} --workers 2",
        "# serve the same database, then export and render (sweep ids: GET /api/sweeps)",
        ".venv/bin/empc serve --port 8000 --workers 0 &",
        f".venv/bin/empc report --api http://127.0.0.1:8000 {sweeps}",
        "# or render the files already exported",
        f".venv/bin/empc report --csv-dir docs/{RESULTS_SUBDIR}",
        "```",
        "",
        "Give the Table I and the robust sweep together (and the trade-off sweep once it ran): the "
        "robust section compares the two arms, the trade-off line reads the curve.",
        "",
    ]


def _build_text(build: Mapping[str, str]) -> str:
    return " + ".join(
        f"{key.removesuffix('_backend')} {build.get(key, '?')}" for key in SOLVER_BUILD_KEYS
    )


def solver_builds(data: ReportData, builds: Mapping[int, Mapping[str, str]]) -> list[str]:
    """Which MPC and IPOPT back ends the counted runs recorded, and the baseline names whose
    replicates ran on different builds; nothing for an export without the record."""
    if not builds:
        return []
    done = data.done.dropna(subset=["id"])
    texts = done["id"].map(lambda i: _build_text(builds[int(i)]) if int(i) in builds else "")
    parts = []
    for text, rows in done.groupby(texts):
        sweeps = ", ".join(str(int(s)) for s in sorted(set(rows["sweep_id"].dropna())))
        shown = text or "not recorded"
        parts.append(f"{shown}: {counted(len(rows), 'run')} (sweeps {sweeps or '—'})")
    baselines = done[~done["algorithm"].isin(TABLE_ONE_LEARNERS)].assign(build=texts)
    recorded = baselines[baselines["build"] != ""]
    per_name = recorded.groupby("name")["build"].nunique()
    mixed = sorted(per_name[per_name > 1].index)
    text = (
        "Solver builds (the MPC back end and the IPOPT back end each counted run recorded): "
        + "; ".join(parts)
        + ". Baselines are deterministic within one solver build"
    )
    if mixed:
        shown = ", ".join(f"`{name}`" for name in mixed[:5])
        more = f" and {len(mixed) - 5} more" if len(mixed) > 5 else ""
        text += (
            f"; {counted(len(mixed), 'baseline name')} ran on more than one build, so "
            f"{'their replicates' if len(mixed) > 1 else 'its replicates'} may differ: "
            f"{shown}{more}"
        )
    else:
        text += "; no baseline name ran on more than one build"
    return [text + ".", ""]

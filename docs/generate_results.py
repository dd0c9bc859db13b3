"""Write docs/results.md (and its figures) from the exported CSV of a Table I sweep.

    # from a running server: exports runs.csv of the sweep(s) and the traces it needs, then renders
    .venv/bin/python docs/generate_results.py --api http://127.0.0.1:8000 --sweep 1
    # Table I and the extended grid (`empc reproduce --grid extended`) in one report
    .venv/bin/python docs/generate_results.py --api http://127.0.0.1:8000 --sweep 1 --sweep 2
    # from CSV files already exported (runs.csv plus trace-<run id>.csv files beside it)
    .venv/bin/python docs/generate_results.py --runs-csv docs/results/runs.csv

The extended grid's runs carry markers in the "[...]" of their names ("k-obs": the policy observes
steps-since-last-event; "rand20": the summary averages 1 deterministic + 20 randomised-start
episodes), because runs.csv has no config column; runs without markers are the Table I grid.

Nothing in the output is typed by hand: the measured table, the timings, the claim checks and
the figures all come from the CSV files. The paper's numbers are Table I of the paper
(shared/reference/seed-facts.md). The threshold baseline is reported at its best calibrated
threshold per rho_c (lowest mean cost among the thresholds swept), never at a hand-picked one.
"""

from __future__ import annotations

import argparse
import itertools
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

DOCS = Path(__file__).resolve().parent
RESULTS_DIR = DOCS / "results"  # figures and exported CSVs; moves with --output

# Table I of the paper: (return as cost, A_f, E_mpc) per (method, rho_c).
PAPER_TABLE: dict[str, dict[float, tuple[float, float, float]]] = {
    "threshold": {
        0.0: (1.606, 0.118, 1.606),
        0.001: (1.618, 0.118, 1.606),
        0.01: (1.728, 0.118, 1.606),
    },
    "lstdq": {0.0: (0.062, 0.902, 0.062), 0.001: (0.157, 0.931, 0.157), 0.01: (0.66, 0.559, 0.660)},
    "sac": {0.0: (0.058, 0.99, 0.058), 0.001: (0.158, 0.98, 0.058), 0.01: (1.015, 0.922, 0.075)},
    "ddqn": {0.0: (0.056, 0.902, 0.056), 0.001: (0.152, 0.951, 0.055), 0.01: (0.627, 0.5, 0.117)},
    "ddqn_lstm_per": {
        0.0: (0.058, 0.99, 0.058),
        0.001: (0.137, 0.794, 0.056),
        0.01: (0.431, 0.255, 0.171),
    },
    "ppo": {0.0: (0.055, 0.99, 0.058), 0.001: (0.119, 0.594, 0.059), 0.01: (0.634, 0.515, 0.114)},
    "ppo_lstm": {
        0.0: (0.055, 0.99, 0.055),
        0.001: (0.112, 0.594, 0.059),
        0.01: (0.529, 0.515, 0.069),
    },
}
LABELS = {
    "threshold": "Threshold",
    "lstdq": "LSTDQ",
    "sac": "SAC",
    "ddqn": "DDQN",
    "ddqn_lstm_per": "DDQN+LSTM+PER",
    "ppo": "PPO",
    "ppo_lstm": "PPO+LSTM",
    "always": "always (time-triggered)",
    "periodic": "periodic",
}
DEEP_LEARNERS = ("sac", "ddqn", "ddqn_lstm_per", "ppo", "ppo_lstm")
SEED_SUFFIX = re.compile(r"\s+seed=\d+$")
# Name markers of the extended grid (worker.config.OBSERVE_STEPS_MARKER and the "rand" prefix;
# repeated here because the generator runs without the project on its path).
OBSERVE_STEPS_MARKER = "k-obs"
RANDOM_EPISODES_MARKER = re.compile(r"^rand(\d+)$")
TABLE_ONE_RHO_C = (0.0, 0.001, 0.01)
# A run "diverged" when its E_mpc exceeds this: about 17 times the always-trigger closed loop's
# 0.058, i.e. the car has left the path for good (tracking-error cost, not trigger cost).
DIVERGED_E_MPC = 1.0
TARGET_SEEDS = 3  # the seed count; fewer-seed grids get an extrapolated duration
GRID_EVAL_EVERY_EPISODES = 25  # worker.config.GRID_EVAL_EVERY_EPISODES (periodic evaluations)
BEST_EVALUATIONS_CSV = "best_evaluations.csv"  # beside runs.csv, written by the export
BEST_EVALUATION_COLUMNS = (
    "id",
    "evaluations",
    "best_episode",
    "best_cost",
    "best_A_f",
    "best_E_mpc",
)


@dataclass(frozen=True)
class Cell:
    method: str
    variant: str
    rho_c: float
    n: int
    cost_mean: float
    cost_std: float
    a_f_mean: float
    a_f_std: float
    e_mpc_mean: float
    e_mpc_std: float
    run_ids: tuple[int, ...]
    cost_median: float = float("nan")
    diverged: int = 0  # runs of the cell with E_mpc > DIVERGED_E_MPC


def export_from_api(api: str, sweeps: list[int]) -> Path:
    """Export the runs of ``sweeps`` into one runs.csv (plus the best runs' traces beside it)."""
    import io

    import httpx

    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    runs_csv = RESULTS_DIR / "runs.csv"
    frames = []
    for sweep in sweeps:
        response = httpx.get(
            f"{api}/api/runs.csv", params={"sweep_id": sweep, "limit": 100000}, timeout=60
        )
        response.raise_for_status()
        frames.append(pd.read_csv(io.BytesIO(response.content)))
    if len(frames) == 1:
        runs_csv.write_bytes(response.content)
    else:
        pd.concat(frames, ignore_index=True).to_csv(runs_csv, index=False)
    runs = pd.read_csv(runs_csv)
    for run_id in _best_run_ids(_cells(_table_one_rows(_annotate(runs)))):
        trace = httpx.get(f"{api}/api/runs/{run_id}/trace.csv", timeout=60)
        if trace.status_code == 200:
            (RESULTS_DIR / f"trace-{run_id}.csv").write_bytes(trace.content)
    _export_best_evaluations(api, runs, runs_csv.parent / BEST_EVALUATIONS_CSV)
    return runs_csv


def _export_best_evaluations(api: str, runs: pd.DataFrame, path: Path) -> None:
    """Each succeeded Table I learner run's lowest-cost evaluation during training (episodes.csv)."""
    import io

    import httpx

    annotated = _annotate(runs)
    learners = annotated[
        (annotated["status"] == "succeeded")
        & ~annotated["extended"]
        & annotated["algorithm"].isin(PAPER_TABLE)
        & (annotated["algorithm"] != "threshold")
    ]
    rows = []
    for run_id in learners["id"]:
        response = httpx.get(f"{api}/api/runs/{int(run_id)}/episodes.csv", timeout=60)
        if response.status_code != 200:  # deleted meanwhile: the run is simply left out
            continue
        evaluations = pd.read_csv(io.BytesIO(response.content)).dropna(subset=["cost"])
        if evaluations.empty:
            continue
        best = evaluations.loc[evaluations["cost"].idxmin()]
        rows.append(
            {
                "id": int(run_id),
                "evaluations": len(evaluations),
                "best_episode": int(best["episode"]),
                "best_cost": float(best["cost"]),
                "best_A_f": float(best["eval_A_f"]),
                "best_E_mpc": float(best["eval_E_mpc"]),
            }
        )
    pd.DataFrame(rows, columns=BEST_EVALUATION_COLUMNS).to_csv(path, index=False)


def _best_evaluations(runs: pd.DataFrame, path: Path) -> list[str]:
    """Table I's learner cells at each run's best evaluation during training (optimistic)."""
    if not path.exists():
        return []
    best = pd.read_csv(path)
    if best.empty:
        return []
    merged = _succeeded(runs).merge(best, on="id")
    lines = [
        "## Learners at their best evaluation during training",
        "",
        f"Every {GRID_EVAL_EVERY_EPISODES} training episodes a run evaluates its current policy "
        "on the deterministic episode; here each run is taken at its lowest-cost evaluation "
        "(the final one included) instead of its final model. The choice is made on the very "
        "episode that is scored, so these numbers are optimistic: they show what training "
        "passed through, not what it delivers. The best checkpoint is saved with each run "
        "(`best` artifact). Mean ± std over seeds.",
        "",
        "| rho_c | method | n | best cost | final cost | paper | best A_f | best E_mpc |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (rho_c, method), group in sorted(
        merged.groupby(["rho_c", "algorithm"]),
        key=lambda kv: (kv[0][0], list(PAPER_TABLE).index(str(kv[0][1]))),
    ):
        paper = PAPER_TABLE[str(method)].get(float(rho_c))
        n = len(group)
        lines.append(
            f"| {rho_c:g} | {LABELS[str(method)]} | {n} | "
            f"{_fmt(float(group['best_cost'].mean()), _std(group['best_cost']), n)} | "
            f"{_fmt(float(group['cost'].mean()), _std(group['cost']), n)} | "
            f"{paper[0] if paper else ''} | "
            f"{_fmt(float(group['best_A_f'].mean()), _std(group['best_A_f']), n)} | "
            f"{_fmt(float(group['best_E_mpc'].mean()), _std(group['best_E_mpc']), n)} |"
        )
    return [*lines, ""]


def _bracket(name: str, algorithm: str) -> str:
    base = SEED_SUFFIX.sub("", str(name))
    match = re.match(rf"^{re.escape(algorithm)}\[(.+?)\]", base)
    return match.group(1) if match else ""


def _markers(name: str, algorithm: str) -> tuple[str, bool, int]:
    """(baseline variant, observes steps-since-event, randomised evaluation episodes)."""
    variant, observes, random_episodes = [], False, 0
    for part in (p for p in _bracket(name, algorithm).split(",") if p):
        rand = RANDOM_EPISODES_MARKER.match(part)
        if part == OBSERVE_STEPS_MARKER:
            observes = True
        elif rand:
            random_episodes = int(rand.group(1))
        else:
            variant.append(part)
    return ",".join(variant), observes, random_episodes


def _variant(name: str, algorithm: str) -> str:
    return _markers(name, algorithm)[0]


def _annotate(runs: pd.DataFrame) -> pd.DataFrame:
    """Add the name-derived columns: variant, observes_steps, random_episodes, extended."""
    runs = runs.copy()
    parsed = [_markers(n, a) for n, a in zip(runs["name"], runs["algorithm"], strict=True)]
    runs["variant"] = [v for v, _, _ in parsed]
    runs["observes_steps"] = [o for _, o, _ in parsed]
    runs["random_episodes"] = [r for _, _, r in parsed]
    runs["extended"] = runs["observes_steps"] | (runs["random_episodes"] > 0)
    return runs


def _table_one_rows(runs: pd.DataFrame) -> pd.DataFrame:
    return runs[~runs["extended"]]


def _std(values: pd.Series) -> float:
    return float(values.std(ddof=0)) if len(values) > 1 else 0.0


def _cells(runs: pd.DataFrame) -> list[Cell]:
    done = runs[runs["status"] == "succeeded"].copy()
    if "variant" not in done:
        done["variant"] = [
            _variant(n, a) for n, a in zip(done["name"], done["algorithm"], strict=True)
        ]
    cells = []
    for (method, variant, rho_c), group in done.groupby(["algorithm", "variant", "rho_c"]):
        cells.append(
            Cell(
                method=str(method),
                variant=str(variant),
                rho_c=float(rho_c),
                n=len(group),
                cost_mean=float(group["cost"].mean()),
                cost_std=_std(group["cost"]),
                a_f_mean=float(group["A_f"].mean()),
                a_f_std=_std(group["A_f"]),
                e_mpc_mean=float(group["E_mpc"].mean()),
                e_mpc_std=_std(group["E_mpc"]),
                run_ids=tuple(int(i) for i in group["id"]),
                cost_median=float(group["cost"].median()),
                diverged=int((group["E_mpc"] > DIVERGED_E_MPC).sum()),
            )
        )
    return cells


def _best_cells(cells: list[Cell]) -> dict[tuple[str, float], Cell]:
    """One cell per (method, rho_c): calibrated baselines take their best variant."""
    best: dict[tuple[str, float], Cell] = {}
    for cell in cells:
        key = (cell.method, cell.rho_c)
        if key not in best or cell.cost_mean < best[key].cost_mean:
            best[key] = cell
    return best


def _best_run_ids(cells: list[Cell]) -> list[int]:
    """For each rho_c, the run with the lowest cost within the best learned method."""
    best = _best_cells(cells)
    ids = []
    for rho_c in sorted({c.rho_c for c in cells}):
        learned = [
            c for (m, r), c in best.items() if r == rho_c and m in PAPER_TABLE and m != "threshold"
        ]
        if learned:
            ids.append(min(learned, key=lambda c: c.cost_mean).run_ids[0])
    return ids


def _fmt(mean: float, std: float, n: int, digits: int = 3) -> str:
    if n > 1:
        return f"{mean:.{digits}f} ± {std:.{digits}f}"
    return f"{mean:.{digits}f}"


def _table(best: dict[tuple[str, float], Cell], rhos: list[float]) -> list[str]:
    methods = [m for m in PAPER_TABLE if any((m, r) in best for r in rhos)]
    lines = [
        "| rho_c | method | n | cost (-R) measured | paper | median cost | diverged | A_f measured | "
        "paper | E_mpc measured | paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for rho_c in rhos:
        for method in methods:
            cell = best.get((method, rho_c))
            paper = PAPER_TABLE[method].get(rho_c)
            if cell is None:
                continue
            label = LABELS[method] + (f" [{cell.variant}]" if cell.variant else "")
            lines.append(
                f"| {rho_c:g} | {label} | {cell.n} | {_fmt(cell.cost_mean, cell.cost_std, cell.n)} | "
                f"{paper[0] if paper else ''} | {cell.cost_median:.3f} | {cell.diverged} | "
                f"{_fmt(cell.a_f_mean, cell.a_f_std, cell.n)} | "
                f"{paper[1] if paper else ''} | {_fmt(cell.e_mpc_mean, cell.e_mpc_std, cell.n)} | "
                f"{paper[2] if paper else ''} |"
            )
    return lines


def _baseline_table(best: dict[tuple[str, float], Cell], rhos: list[float]) -> list[str]:
    lines = ["| rho_c | baseline | cost (-R) | A_f | E_mpc |", "|---|---|---|---|---|"]
    for rho_c in rhos:
        for method in ("always", "periodic"):
            cell = best.get((method, rho_c))
            if cell is not None:
                label = LABELS[method] + (f" [{cell.variant}]" if cell.variant else "")
                lines.append(
                    f"| {rho_c:g} | {label} | {cell.cost_mean:.3f} | {cell.a_f_mean:.3f} | {cell.e_mpc_mean:.3f} |"
                )
    return lines


def _claims(best: dict[tuple[str, float], Cell], rhos: list[float]) -> list[str]:
    """The paper's claims, each checked against the measured cells."""
    lines = []
    for rho_c in rhos:
        have = {m: best[(m, rho_c)] for m in PAPER_TABLE if (m, rho_c) in best}
        deep = {m: c for m, c in have.items() if m in DEEP_LEARNERS}
        if not deep:
            continue
        best_deep = min(deep.values(), key=lambda c: c.cost_mean)
        for reference in ("threshold", "lstdq"):
            if reference in have:
                beaten = [
                    LABELS[m] for m, c in deep.items() if c.cost_mean < have[reference].cost_mean
                ]
                verdict = (
                    "holds"
                    if len(beaten) == len(deep)
                    else f"holds for {len(beaten)} of {len(deep)}"
                )
                lines.append(
                    f"- rho_c = {rho_c:g}: every deep-RL method beats {LABELS[reference]} "
                    f"({have[reference].cost_mean:.3f}): **{verdict}** (best deep: {LABELS[best_deep.method]}, {best_deep.cost_mean:.3f})."
                )
        paper_best = min((PAPER_TABLE[m][rho_c][0], m) for m in DEEP_LEARNERS)[1]
        same = best_deep.method == paper_best
        lines.append(
            f"- rho_c = {rho_c:g}: the paper's best deep method is {LABELS[paper_best]}; measured best is "
            f"{LABELS[best_deep.method]}: **{'reproduced' if same else 'not reproduced'}**."
        )
        periodic = best.get(("periodic", rho_c))
        if periodic is not None:
            verdict = "beats" if best_deep.cost_mean < periodic.cost_mean else "does not beat"
            lines.append(
                f"- rho_c = {rho_c:g} (not a claim of the paper): the best deep method "
                f"({LABELS[best_deep.method]}, {best_deep.cost_mean:.3f}) **{verdict}** the best "
                f"fixed schedule, periodic [{periodic.variant}] ({periodic.cost_mean:.3f})."
            )
        by_median = min(deep.values(), key=lambda c: c.cost_median)
        lines.append(
            f"- rho_c = {rho_c:g}: by median cost over seeds (not swayed by one diverged seed) the "
            f"best deep method is {LABELS[by_median.method]} ({by_median.cost_median:.3f}; "
            f"paper's best: {LABELS[paper_best]}, {PAPER_TABLE[paper_best][rho_c][0]:.3f})."
        )
    trend = []
    for method in DEEP_LEARNERS:
        values = [best[(method, r)].a_f_mean for r in rhos if (method, r) in best]
        if len(values) == len(rhos) > 1:
            trend.append(all(b <= a + 1e-9 for a, b in itertools.pairwise(values)))
    if trend:
        lines.append(
            f"- A_f falls as rho_c grows: **holds for {sum(trend)} of {len(trend)}** deep methods."
        )
    return lines


def _differences(runs: pd.DataFrame, best: dict[tuple[str, float], Cell]) -> list[str]:
    """What differs from the paper and why: counts from the CSV, reasons from the sources."""
    learned = _succeeded(runs)
    learned = learned[learned["algorithm"].isin((*DEEP_LEARNERS, "lstdq"))]
    if learned.empty:
        return []
    diverged = learned[learned["E_mpc"] > DIVERGED_E_MPC]
    per_method = ", ".join(
        f"{LABELS[str(m)]} {int((g['E_mpc'] > DIVERGED_E_MPC).sum())}/{len(g)}"
        for m, g in learned.groupby("algorithm")
    )
    lines = [
        "## What differs from the paper, and why",
        "",
        f"- **Diverging seeds.** {len(diverged)} of {len(learned)} learner runs end with a policy "
        f"under which the car leaves the path (E_mpc > {DIVERGED_E_MPC:g}); per method: "
        f"{per_method}. One such seed dominates a cell's mean, hence the median column. The "
        "paper prints one number per cell and does not say how many seeds or which checkpoint; "
        "here every seed counts and the summary is the final model's evaluation (the best "
        "periodic checkpoint is saved beside it as `best`). With the paper's 12-number "
        "observation the policy cannot tell how stale its plan is; the ablation below appends "
        "steps-since-last-event to it.",
    ]
    thresholds = [best[("threshold", r)] for r in TABLE_ONE_RHO_C if ("threshold", r) in best]
    if thresholds:
        measured = ", ".join(f"{c.cost_mean:.3f} at rho_c = {c.rho_c:g}" for c in thresholds)
        lines.append(
            f"- **Threshold.** The calibrated threshold (best of the swept values) costs "
            f"{measured}, against the paper's 1.606-1.728. The paper's row cannot be traced to "
            "its code: the reference threshold script is hard-coded to trigger at every step, "
            "which would give A_f = 1, not the printed 0.118."
        )
    lines += [
        "- **Path period.** P = 50 m, as in the code that produced Table I; the paper's text "
        "says 100 m, with which the task is nearly trivial from the paper's initial state.",
        "- **A_f counts step 0.** The first step always solves (there is no plan yet); it is "
        "counted in A_f and charged rho_c, so cost = E_mpc + rho_c x solves holds exactly.",
        "- **MPC.** One compiled Gauss-Newton SQP solver, warm-started from the shifted plan, "
        "instead of rebuilding the IPOPT problem at each trigger; its closed-loop E_mpc matches "
        "IPOPT's (`docs/bench/nmpc.md`), so the costs are comparable and the grid is fast.",
        "",
    ]
    return lines


def _in_short(best: dict[tuple[str, float], Cell], rhos: list[float]) -> list[str]:
    """The users' question answered from the table: which trigger policy is best per rho_c."""
    lines = []
    for rho_c in rhos:
        at_rho = {m: c for (m, r), c in best.items() if r == rho_c}
        if not at_rho:
            continue
        overall = min(at_rho.values(), key=lambda c: c.cost_mean)
        learned = [c for m, c in at_rho.items() if m in DEEP_LEARNERS or m == "lstdq"]
        always = at_rho.get("always")
        parts = [
            f"- **rho_c = {rho_c:g}**: lowest mean cost "
            f"{_method_label(overall.method, overall.variant, False)} ({overall.cost_mean:.3f} "
            f"at A_f {overall.a_f_mean:.2f})"
        ]
        if learned:
            top = min(learned, key=lambda c: c.cost_mean)
            steady = [c for c in learned if c.diverged == 0]
            parts.append(
                f"; best learner {LABELS[top.method]} ({top.cost_mean:.3f} at A_f "
                f"{top.a_f_mean:.2f}); learners without a diverged seed: "
                + (", ".join(LABELS[c.method] for c in steady) if steady else "none")
            )
        if always is not None:
            parts.append(f"; always-triggering {always.cost_mean:.3f}")
        lines.append("".join(parts) + ".")
    if not lines:
        return []
    return [
        "## In short",
        "",
        "Which trigger policy balances tracking cost against MPC computation best, per rho_c "
        "(Table I's cells below, calibrated baselines at their best setting):",
        "",
        *lines,
        "",
    ]


def _pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of points not dominated in (A_f, E_mpc), both minimised."""
    front = []
    for i, (a, e) in enumerate(points):
        dominated = any(
            (a2 <= a and e2 <= e) and (a2 < a or e2 < e)
            for j, (a2, e2) in enumerate(points)
            if j != i
        )
        if not dominated:
            front.append(i)
    return front


def _save_pareto_axes(fig: Any, ax: Any, title: str, filename: str) -> str:
    """Label an A_f vs E_mpc plot (log E_mpc), save it under RESULTS_DIR; its path for the doc."""
    import matplotlib.pyplot as plt

    ax.set_xlabel("trigger frequency A_f")
    ax.set_ylabel("MPC cost E_mpc")
    ax.set_yscale("log")
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(RESULTS_DIR / filename, dpi=120)
    plt.close(fig)
    return f"results/{filename}"


def _figures(runs: pd.DataFrame, best_ids: list[int], traces_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = runs[(runs["status"] == "succeeded") & runs["A_f"].notna() & runs["E_mpc"].notna()]
    written = []
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for algorithm, group in done.groupby("algorithm"):
        ax.scatter(
            group["A_f"],
            group["E_mpc"],
            label=LABELS.get(str(algorithm), str(algorithm)),
            s=18,
            alpha=0.8,
        )
    points = list(zip(done["A_f"], done["E_mpc"], strict=True))
    front = sorted((points[i] for i in _pareto(points)), key=lambda p: p[0])
    if front:
        ax.plot([p[0] for p in front], [p[1] for p in front], "k--", lw=1, label="Pareto front")
    written.append(_save_pareto_axes(fig, ax, "A_f vs E_mpc, every succeeded run", "pareto.png"))

    traces = [(run_id, traces_dir / f"trace-{run_id}.csv") for run_id in best_ids]
    traces = [(run_id, path) for run_id, path in traces if path.exists()]
    if traces:
        fig, axes = plt.subplots(
            len(traces) + 1, 1, figsize=(7, 2.2 * (len(traces) + 1)), sharex=True
        )
        by_id = runs.set_index("id")
        for run_id, path in traces:
            trace = pd.read_csv(path)
            row = by_id.loc[run_id]
            axes[0].plot(
                trace["t"],
                trace["tracking_error"],
                label=f"{LABELS.get(row['algorithm'], row['algorithm'])}, rho_c={row['rho_c']:g}",
            )
        axes[0].set_ylabel("tracking error (m)")
        axes[0].legend(fontsize=7)
        for ax, (run_id, path) in zip(axes[1:], traces, strict=True):
            trace = pd.read_csv(path)
            row = by_id.loc[run_id]
            ax.stem(trace["t"], trace["a"], basefmt=" ")
            ax.set_ylabel("a_t")
            ax.set_title(
                f"{LABELS.get(row['algorithm'], row['algorithm'])}, rho_c={row['rho_c']:g} (run {run_id})",
                fontsize=8,
            )
        axes[-1].set_xlabel("t (s)")
        fig.tight_layout()
        fig.savefig(RESULTS_DIR / "best_traces.png", dpi=120)
        plt.close(fig)
        written.append("results/best_traces.png")
    return written


def _timing(runs: pd.DataFrame) -> list[str]:
    """How long each sweep took: wall clock from queueing to its last run, and worker time."""
    lines = []
    groups = runs.groupby("sweep_id") if "sweep_id" in runs else [(None, runs)]
    for _, sweep in groups:
        created = pd.to_datetime(sweep["created_at"], utc=True)
        finished = pd.to_datetime(sweep["finished_at"], utc=True)
        if finished.isna().all():
            continue
        span = (finished.max() - created.min()).total_seconds()
        busy = float(sweep["wall_time_s"].fillna(0).sum())
        done = int(finished.notna().sum())
        name = "The extended grid" if bool(sweep["extended"].all()) else "The Table I grid"
        line = (
            f"- {name} took {span / 60:.1f} min from queueing to its last finished run "
            f"({done} of {len(sweep)} runs finished), including any time it waited while "
            f"interrupted or shared the machine. Its runs add up to {busy / 60:.1f} worker-minutes, "
            f"{busy / 120:.1f} min of wall clock on 2 workers without interruptions."
        )
        seeds = _seed_count(sweep)
        if seeds < TARGET_SEEDS:
            learned = sweep["algorithm"].isin(PAPER_TABLE) & (sweep["algorithm"] != "threshold")
            learner_s = float(sweep.loc[learned, "wall_time_s"].fillna(0).sum())
            scaled = busy - learner_s + learner_s * TARGET_SEEDS / seeds
            line += (
                f" With {TARGET_SEEDS} seeds instead of {seeds} its learner runs would take "
                f"about {scaled / 120:.0f} min on 2 workers (learner time x {TARGET_SEEDS}/{seeds})."
            )
        lines.append(line)
    return lines


# --- beyond the paper: extended grid sections -------------------------------------------------

PROTOCOL_LABELS = {0: "1 deterministic"}


def _protocol(random_episodes: int) -> str:
    return PROTOCOL_LABELS.get(random_episodes, f"1 deterministic + {random_episodes} randomised")


def _method_label(method: str, variant: str, observes: bool) -> str:
    label = LABELS.get(method, method) + (f" [{variant}]" if variant else "")
    return label + (" + steps-since-event" if observes else "")


def _succeeded(runs: pd.DataFrame) -> pd.DataFrame:
    return runs[runs["status"] == "succeeded"]


def _best_variant_rows(group: pd.DataFrame) -> pd.DataFrame:
    """A calibrated baseline's rows at its lowest-mean-cost variant; other methods unchanged."""
    if group["variant"].nunique() <= 1:
        return group
    means = group.groupby("variant")["cost"].mean()
    return group[group["variant"] == means.idxmin()]


def _mpc_time_saved(runs: pd.DataFrame) -> list[str]:
    """Always's MPC seconds per episode minus each method's, per protocol and rho_c."""
    done = _succeeded(runs).dropna(subset=["mpc_time_s"])
    lines = [
        "| evaluation episodes | rho_c | method | n | MPC s/episode | always MPC s/episode | "
        "saved s/episode | saved % | saved s/episode from solve counts |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rows = 0
    for (random_episodes, rho_c), at_rho in done.groupby(["random_episodes", "rho_c"]):
        always = at_rho[(at_rho["algorithm"] == "always") & ~at_rho["observes_steps"]]
        if always.empty:
            continue
        # Always-triggering flies the same closed loop at every rho_c (rho_c only enters its
        # reward), so its runs at all rho_c of this protocol are repeats of one measurement:
        # pooling them damps the load noise of any single run.
        repeats = done[
            (done["random_episodes"] == random_episodes)
            & (done["algorithm"] == "always")
            & ~done["observes_steps"]
        ]
        always_s = float(repeats["mpc_time_s"].mean())
        always_solves = float(repeats["mpc_solves"].mean())
        per_solve_s = always_s / always_solves if always_solves > 0 else float("nan")
        others = at_rho[at_rho["algorithm"] != "always"]
        for (method, observes), group in others.groupby(["algorithm", "observes_steps"]):
            chosen = _best_variant_rows(group)
            saved = always_s - chosen["mpc_time_s"]
            # Timing-noise-free estimate: solves avoided times always's mean time per solve.
            counted = (always_solves - chosen["mpc_solves"]) * per_solve_s
            variant = str(chosen["variant"].iloc[0])
            percent = 100.0 * float(saved.mean()) / always_s if always_s > 0 else float("nan")
            lines.append(
                f"| {_protocol(int(random_episodes))} | {rho_c:g} | "
                f"{_method_label(str(method), variant, bool(observes))} | {len(chosen)} | "
                f"{_fmt(float(chosen['mpc_time_s'].mean()), _std(chosen['mpc_time_s']), len(chosen))} | "
                f"{always_s:.3f} | {_fmt(float(saved.mean()), _std(saved), len(chosen))} | "
                f"{percent:.0f} | {_fmt(float(counted.mean()), _std(counted), len(chosen))} |"
            )
            rows += 1
    if not rows:
        return []
    return [
        "## MPC wall time saved against always-triggering",
        "",
        "Seconds of MPC solving per evaluation episode (the run summary's `mpc_time_s`): "
        "always-triggering's minus each method's at the same rho_c and evaluation, mean ± std "
        "over seeds. The always-triggering reference is the mean of its runs at every rho_c of "
        "the same evaluation protocol: rho_c does not change its closed loop, so they repeat one "
        "measurement. "
        "Calibrated baselines are shown at their lowest-cost variant. Times depend on the machine "
        "and its load while the grid ran, and a solve's time on the state it starts from, so the "
        "last column also gives the saving as solves avoided times always-triggering's mean time "
        "per solve, which no timing noise enters.",
        "",
        *lines,
        "",
    ]


def _rho_sweep_rows(runs: pd.DataFrame) -> pd.DataFrame:
    done = _succeeded(runs)
    extended = done[done["extended"] & ~done["observes_steps"]]
    if "tags" in extended and extended["tags"].notna().any():
        extended = extended[extended["tags"].fillna("").str.contains("rho-sweep", regex=False)]
    return extended.dropna(subset=["A_f", "E_mpc"])


def _rho_sweep_cells(runs: pd.DataFrame) -> list[Cell]:
    return _cells(_rho_sweep_rows(runs))


def _rho_sweep_table(runs: pd.DataFrame) -> list[str]:
    cells = sorted(_rho_sweep_cells(runs), key=lambda c: (c.method, c.variant, c.rho_c))
    if not cells:
        return []
    front = set(_pareto([(c.a_f_mean, c.e_mpc_mean) for c in cells]))
    lines = [
        "## rho_c sweep: the A_f vs E_mpc trade-off",
        "",
        f"Each learner and baseline at rho_c in {{{', '.join(f'{r:g}' for r in sorted({c.rho_c for c in cells}))}}}, "
        "mean ± std over seeds, every run evaluated on 1 deterministic + randomised-start episodes "
        "(see the robustness note). `front`: the cell's mean (A_f, E_mpc) is not dominated by any "
        "other cell of the sweep (both minimised).",
        "",
        "| method | rho_c | n | cost (-R) | A_f | E_mpc | front |",
        "|---|---|---|---|---|---|---|",
    ]
    for index, cell in enumerate(cells):
        lines.append(
            f"| {_method_label(cell.method, cell.variant, False)} | {cell.rho_c:g} | {cell.n} | "
            f"{_fmt(cell.cost_mean, cell.cost_std, cell.n)} | {_fmt(cell.a_f_mean, cell.a_f_std, cell.n)} | "
            f"{_fmt(cell.e_mpc_mean, cell.e_mpc_std, cell.n)} | {'yes' if index in front else 'no'} |"
        )
    return [*lines, ""]


def _rho_sweep_figure(runs: pd.DataFrame) -> str | None:
    cells = _rho_sweep_cells(runs)
    if not cells:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    series = sorted({(c.method, c.variant) for c in cells})
    for method, variant in series:
        line = sorted(
            (c for c in cells if (c.method, c.variant) == (method, variant)), key=lambda c: c.rho_c
        )
        ax.errorbar(
            [c.a_f_mean for c in line],
            [c.e_mpc_mean for c in line],
            xerr=[c.a_f_std for c in line],
            yerr=[c.e_mpc_std for c in line],
            marker="o",
            ms=4,
            lw=1,
            capsize=2,
            label=_method_label(method, variant, False),
        )
        if method in ("always", "periodic"):
            continue  # rho_c does not change a fixed schedule: its points coincide, no labels
        for c in line:
            ax.annotate(f"{c.rho_c:g}", (c.a_f_mean, c.e_mpc_mean), fontsize=6, alpha=0.7)
    front = sorted(
        (cells[i] for i in _pareto([(c.a_f_mean, c.e_mpc_mean) for c in cells])),
        key=lambda c: c.a_f_mean,
    )
    ax.plot(
        [c.a_f_mean for c in front],
        [c.e_mpc_mean for c in front],
        "k--",
        lw=1,
        label="Pareto front",
    )
    title = "rho_c sweep: mean A_f vs E_mpc per method (labels: the learners' rho_c)"
    return _save_pareto_axes(fig, ax, title, "pareto_rho_sweep.png")


def _ablation_table(runs: pd.DataFrame) -> list[str]:
    """With vs without steps-since-event: same algorithm, rho_c and evaluation protocol."""
    done = _succeeded(runs)
    extended = done[done["extended"]]
    lines = [
        "| rho_c | algorithm | n without / with | cost without | cost with | A_f without | "
        "A_f with | E_mpc without | E_mpc with |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    better = pairs = 0
    keys = extended[extended["observes_steps"]].groupby(["algorithm", "rho_c", "random_episodes"])
    for (method, rho_c, random_episodes), with_obs in sorted(
        keys, key=lambda kv: (kv[0][1], kv[0][0])
    ):
        without = extended[
            (extended["algorithm"] == method)
            & (extended["rho_c"] == rho_c)
            & (extended["random_episodes"] == random_episodes)
            & ~extended["observes_steps"]
        ]
        if without.empty:
            continue
        columns = []
        for key in ("cost", "A_f", "E_mpc"):
            for group in (without, with_obs):
                columns.append(_fmt(float(group[key].mean()), _std(group[key]), len(group)))
        lines.append(
            f"| {rho_c:g} | {LABELS.get(str(method), str(method))} | {len(without)} / {len(with_obs)} | "
            + " | ".join(columns)
            + " |"
        )
        pairs += 1
        better += bool(with_obs["cost"].mean() < without["cost"].mean())
    if not pairs:
        return []
    return [
        "## Ablation: observing steps-since-last-event",
        "",
        "The non-recurrent learners with the paper's 12-number observation (without) and with "
        "steps-since-last-event appended (with); same algorithm, rho_c, seeds, budget and "
        "evaluation. Mean ± std over seeds.",
        "",
        *lines,
        "",
        f"- Observing steps-since-event lowers the mean cost in **{better} of {pairs}** "
        "(algorithm, rho_c) cells.",
        "",
    ]


def _pooled(group: pd.DataFrame, key: str) -> tuple[float, float, bool]:
    """(mean, std, per-episode) of ``key`` over every final-evaluation episode of ``group``.

    Each run holds the mean and population std (``<key>_std``) of its episodes, all runs the same
    number of episodes, so the pooled std is sqrt(mean(std_i^2) + var(mean_i)). Runs stored
    before the spread was recorded have no ``<key>_std``: the std is then over seeds only
    (``per-episode`` False).
    """
    means = group[key].astype(float)
    spread_column = f"{key}_std"
    spreads = group.get(spread_column, None)
    if spreads is None or spreads.isna().any():
        return float(means.mean()), _std(means), False
    pooled = (spreads.astype(float) ** 2).mean() + means.var(ddof=0)
    return float(means.mean()), float(pooled**0.5), True


def _robustness(runs: pd.DataFrame) -> list[str]:
    done = _succeeded(runs)
    randomised = done[(done["random_episodes"] > 0) & ~done["observes_steps"]]
    if randomised.empty:
        return []
    counts = sorted({int(n) for n in randomised["random_episodes"]})
    deterministic = done[~done["extended"]]
    rows: list[tuple[float, str]] = []
    seeds_only = False
    for (method, variant, rho_c), group in randomised.groupby(["algorithm", "variant", "rho_c"]):
        same = deterministic[
            (deterministic["algorithm"] == method)
            & (deterministic["variant"] == variant)
            & (deterministic["rho_c"] == rho_c)
        ]
        cells = []
        for key in ("cost", "A_f", "E_mpc"):
            table_one = (
                _fmt(float(same[key].mean()), _std(same[key]), len(same)) if len(same) else "—"
            )
            mean, std, per_episode = _pooled(group, key)
            seeds_only |= not per_episode
            cells += [table_one, f"{mean:.3f} ± {std:.3f}{'' if per_episode else ' †'}"]
        row = (
            f"| {rho_c:g} | {_method_label(str(method), str(variant), False)} | {len(group)} | "
            + " | ".join(cells)
            + " |"
        )
        rows.append((float(rho_c), row))
    episodes = " or ".join(str(1 + n) for n in counts)
    lines = [
        "## Robustness: randomised initial states",
        "",
        f"The extended grid's runs are evaluated on 1 deterministic episode from the paper's x0 "
        f"plus {', '.join(str(n) for n in counts)} episodes from randomised initial states "
        "(x0 perturbed by Gaussian noise of `scenario.initial_state_noise`, drawn from the run's "
        "seed); the run summary (cost, A_f, E_mpc, MPC time) is the mean over all of those "
        "episodes, so one lucky or unlucky start weighs 1/21, not 1. Below, each cell of the "
        f"extended grid: mean ± std over all its {episodes} evaluation episodes per seed, pooled "
        "over its seeds, beside the same method and rho_c in the Table I sweep (deterministic "
        "episode only, mean ± std over seeds; — where Table I has no such cell).",
        "",
        "| rho_c | method | seeds | cost, Table I | cost, randomised starts | A_f, Table I | "
        "A_f, randomised starts | E_mpc, Table I | E_mpc, randomised starts |",
        "|---|---|---|---|---|---|---|---|---|",
        *(row for _, row in sorted(rows, key=lambda item: item[0])),
        "",
    ]
    if seeds_only:
        lines += [
            "† stored without its per-episode spread: the std is over seeds only.",
            "",
        ]
    return lines


def _beyond_the_paper(runs: pd.DataFrame) -> list[str]:
    return [
        *_mpc_time_saved(runs),
        *_rho_sweep_table(runs),
        *_ablation_table(runs),
        *_robustness(runs),
    ]


def _seed_count(runs: pd.DataFrame) -> int:
    """Seeds per learner cell of a grid (3 when the CSV holds none of its learners)."""
    learners = runs[runs["algorithm"].isin(PAPER_TABLE) & (runs["algorithm"] != "threshold")]
    if learners.empty:
        return 3
    return int(learners.groupby(["algorithm", "rho_c", "observes_steps"])["seed"].nunique().max())


def _how_to_regenerate(runs: pd.DataFrame) -> list[str]:
    sweeps = sorted({int(s) for s in runs["sweep_id"].dropna()}) if "sweep_id" in runs else []
    sweep_args = (
        " ".join(f"--sweep {s}" for s in sweeps) or "--sweep <table1 id> --sweep <extended id>"
    )
    table_one_seeds = _seed_count(runs[~runs["extended"]]) if "extended" in runs else 3
    extended_seeds = _seed_count(runs[runs["extended"]]) if "extended" in runs else 3
    return [
        "## How to regenerate",
        "",
        "```sh",
        "# the Table I grid and the extended grid (rho_c sweep, ablation, randomised starts);",
        "# re-running either command resumes its sweep without redoing finished runs",
        f".venv/bin/empc reproduce --budget paper --seeds {table_one_seeds}",
        ".venv/bin/empc reproduce --grid extended --learners ddqn_lstm_per,ppo_lstm --budget paper "
        f"--seeds {extended_seeds}",
        "# serve the same database, then export and render (sweep ids: GET /api/sweeps)",
        ".venv/bin/empc serve --port 8000 --workers 0 &",
        f".venv/bin/python docs/generate_results.py --api http://127.0.0.1:8000 {sweep_args}",
        "```",
        "",
    ]


def _completion(runs: pd.DataFrame) -> list[str]:
    """A prominent warning when the sweep has not finished: the tables then cover part of it."""
    unfinished = runs[runs["status"].isin(["queued", "running"])]
    if not len(unfinished):
        return []
    done = int((runs["status"] == "succeeded").sum())
    return [
        f"**Partial results: {done} of {len(runs)} runs have succeeded; {len(unfinished)} are still "
        "queued or running and are left out. Cells with n below the seed count are incomplete.**",
        "",
    ]


def _or_none(table: list[str], message: str) -> list[str]:
    """A markdown table, or ``message`` when it has no rows beyond its two header lines."""
    return table if len(table) > 2 else [message]


def render(runs_csv: Path, machine: str) -> str:
    all_runs = _annotate(pd.read_csv(runs_csv))
    runs = _table_one_rows(all_runs)
    cells = _cells(runs)
    best = _best_cells(cells)
    rhos = sorted({c.rho_c for c in cells})
    seeds_per_cell = max((c.n for c in cells if c.method in DEEP_LEARNERS), default=0)
    figures = _figures(runs, _best_run_ids(cells), runs_csv.parent) if len(runs) else []
    extended_figure = _rho_sweep_figure(all_runs)
    if extended_figure:
        figures.append(extended_figure)
    lines = [
        "# Results: Table I reproduced",
        "",
        f"Generated by `docs/generate_results.py` from `{runs_csv.relative_to(DOCS) if runs_csv.is_relative_to(DOCS) else runs_csv}`; "
        "do not edit by hand. Cost is -R (the paper prints returns as positive costs); "
        f"measured cells show mean ± std over seeds (up to {seeds_per_cell} per cell).",
        "",
        f"Report generated on: {machine}",
        "",
        *_completion(all_runs),
        *_timing(all_runs),
        "",
        *_in_short(best, rhos),
        "## Table I: measured beside the paper",
        "",
        *_or_none(_table(best, rhos), "No Table I runs in this CSV."),
        "",
        "Threshold: the best of the thresholds swept per rho_c (variant and value in brackets).",
        "",
        "## Baselines beyond the paper",
        "",
        *_or_none(_baseline_table(best, rhos), "No Table I baseline runs in this CSV."),
        "",
        "## The paper's claims, checked",
        "",
        *(_claims(best, rhos) or ["No Table I learner runs to check the claims against."]),
        "",
        *_differences(runs, best),
        *_best_evaluations(runs, runs_csv.parent / BEST_EVALUATIONS_CSV),
        *_beyond_the_paper(all_runs),
        "## Figures",
        "",
        *[f"![{Path(f).stem}]({f})" for f in figures],
        "",
    ]
    lines += _how_to_regenerate(all_runs)
    failed = all_runs[all_runs["status"] != "succeeded"]
    if len(failed):
        lines += [
            f"{len(failed)} run(s) did not succeed and are left out: "
            + ", ".join(str(i) for i in failed["id"]),
            "",
        ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--api", help="Base URL of a running server to export from.")
    parser.add_argument(
        "--sweep",
        type=int,
        action="append",
        help="Sweep id (with --api); repeat it to report Table I and the extended grid together.",
    )
    parser.add_argument("--runs-csv", type=Path, help="An exported runs.csv (traces beside it).")
    parser.add_argument("--output", type=Path, default=DOCS / "results.md")
    args = parser.parse_args()
    global RESULTS_DIR
    RESULTS_DIR = args.output.resolve().parent / "results"
    if args.api:
        if args.sweep is None:
            parser.error("--sweep is required with --api")
        runs_csv = export_from_api(args.api, args.sweep)
    elif args.runs_csv:
        runs_csv = args.runs_csv.resolve()
    else:
        parser.error("give --api and --sweep, or --runs-csv")
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(DOCS.parent / "bench"))
    from machine import machine_info

    text = render(runs_csv, machine_info())
    args.output.write_text(text)
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

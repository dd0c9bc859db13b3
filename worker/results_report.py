"""``empc report``: render docs/results.md from a sweep's exported CSVs.

    # export runs.csv, evaluation_episodes.csv (and run_configs.json) of the sweep(s) into
    # docs/results/, then render
    empc report --api http://127.0.0.1:8000 --sweep 1 [--sweep 2] [--output docs/results.md]
    # render from files already exported
    empc report --csv-dir docs/results

Nothing in the output is typed by hand but the paper's Table I (``worker.config.paper.TABLE_ONE``): the tables,
the calibration of the baselines, the paired comparisons, the claims, the timings and the
figure are computed from the exported files. Baseline settings are chosen on validation starts
only (``validation_cost``), never on the x0 or test cost; test starts are only scored.

Several sweeps are read together (the robust grid's safe arm is compared with the Table I
grid's learners, its paper arm); a run name planned by two sweeps (the baselines both grids
plan) is counted once (``deduplicate``). With safe-arm runs present the report adds the robust
grid's section: every learner x arm beside the calibrated baselines, the best learned
configuration per rho_c chosen on validation starts, a verdict on each goal line, and that
configuration's RunConfig as ``docs/results/best_trigger_rho_<rho_c>.json``.

Statistics are pure functions (``summarize``, ``outcome_counts``, ``choose_by_validation``,
``paired_costs``, ``paired_bootstrap``) so that they can be tested on numbers known in advance.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pandas as pd

from worker.config import RunConfig
from worker.config.grids.planning import (
    DEFAULT_GRID_SEEDS,
    GRID_TEST_STARTS,
    GRID_VALIDATION_STARTS,
    LEARNER_TAG,
    TABLE_ONE_LEARNERS,
    TABLE_ONE_PERIODS,
    TABLE_ONE_TAG,
)
from worker.config.grids.robust import (
    ROBUST_GUARD,
    ROBUST_RHO_C,
    ROBUST_TAG,
    SAFE_ARM_TAG,
    robust_runs,
)
from worker.config.grids.table_one import TABLE_ONE_RHO_C, table_one_runs
from worker.config.grids.tradeoff import TRADEOFF_RHO_C, TRADEOFF_TAG
from worker.config.methods import method_parts
from worker.config.paper import table_one_cell
from worker.config.sink import (
    MODEL_BEST,
    MODEL_FINAL,
    OFF_PATH_E_MPC,
    OUTCOMES,
    SET_TEST,
    SET_VALIDATION,
    SET_X0,
    SUMMARY_KEYS,
)
from worker.runner.machine import machine_info

RUNS_CSV = "runs.csv"
EPISODES_CSV = "evaluation_episodes.csv"
# run id -> {"name", "sweep_id", "config", "guard_solves": {model: mean per test episode}} of the
# learner runs at ROBUST_RHO_C, from GET /api/runs/{id} (runs.csv has no config column)
RUN_CONFIGS_JSON = "run_configs.json"
BEST_TRIGGER_JSON = "best_trigger_rho_{rho_c:g}.json"  # the best learned configuration's RunConfig
FIGURE = "tradeoff.png"
RESULTS_SUBDIR = "results"  # beside the output: exported CSVs and the figure
DEFAULT_OUTPUT = Path("docs/results.md")
REPORT_WORKERS = 2  # the wall-time estimate's worker count (the project's machines: 2 cores)
TABLE_ONE_GOAL_MINUTES = 60.0  # goal: the Table I grid's wall clock on REPORT_WORKERS workers
TABLE_ONE_GOAL_SEEDS = 3  # ... at this many seeds per learner cell
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 20_240_601  # fixed: the same CSVs always give the same intervals
CONFIDENCE = 0.95
EXPORT_LIMIT = 100_000
SUCCEEDED = "succeeded"
UNFINISHED = frozenset({"queued", "running"})
TAG_SEPARATOR = ";"  # runs.csv joins a run's tags with it
# The two arms of the robust comparison: the paper arm (the Table I grid's learners: the
# paper's observation, no guard) and the safe arm (the robust grid's learners, tag safe-arm).
ARM_PAPER = "paper"
ARM_SAFE = "safe"
ARMS: tuple[str, ...] = (ARM_PAPER, ARM_SAFE)
GUARDED_VARIANT = "tracking_error_or_steps"  # the guarded threshold rule's variant
GOAL_SEEDS = DEFAULT_GRID_SEEDS  # a verdict on fewer seeds of the configuration is provisional
# The trade-off curve's points: the robust grid's rho_c and the trade-off grid's.
TRADEOFF_CURVE_RHO_C: tuple[float, ...] = tuple(sorted({*ROBUST_RHO_C, *TRADEOFF_RHO_C}))
TRADEOFF_MIN_RHO_C = min(TRADEOFF_CURVE_RHO_C)
GRID_LABELS: dict[str, str] = {
    TABLE_ONE_TAG: "Table I grid",
    ROBUST_TAG: "robust grid",
    "extended": "extended grid",
    TRADEOFF_TAG: "trade-off sweep",
}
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

LABELS: dict[str, str] = {
    "lstdq": "LSTDQ",
    "sac": "SAC",
    "ddqn": "DDQN",
    "ddqn_lstm_per": "DDQN+LSTM+PER",
    "ppo": "PPO",
    "ppo_lstm": "PPO+LSTM",
    "always": "always (k1)",
    "periodic": "periodic",
    "threshold": "threshold",
    "random": "random",
}
MODEL_LABELS = {MODEL_FINAL: "final", MODEL_BEST: "selected"}

RUN_NUMERIC = ("id", "rho_c", "seed", "total_steps", *SUMMARY_KEYS, "sweep_id")
RUN_TEXT = (
    "name",
    "algorithm",
    "method",
    "status",
    "action_selection",
    "tags",
    "created_at",
    "started_at",
    "finished_at",
)
EPISODE_NUMERIC = (
    "run_id",
    "attempt",
    "index",
    "return",
    "cost",
    "A_f",
    "E_mpc",
    "mpc_solves",
    "mpc_time_s",
    "length",
)
EPISODE_TEXT = ("model", "set", "outcome")


# --- the Table I grid's methods ----------------------------------------------------------------


@dataclass(frozen=True)
class GridMethod:
    """A method the Table I or robust grid plans: its label in runs.csv, algorithm, setting.

    ``arm`` is ``paper`` for the Table I grid's learners, ``safe`` for the robust grid's (tag
    safe-arm), empty for baselines; ``variant`` is a threshold's variant, ``period`` a period's
    steps (both from the planned config, never parsed from the label).
    """

    label: str
    algorithm: str
    setting: str  # "k3", "tracking_error=0.01"; "" for learners and always
    arm: str = ""
    variant: str = ""
    period: int | None = None

    @property
    def same_as_always(self) -> bool:
        """periodic k1 triggers at every step: the same policy as always-triggering."""
        return self.algorithm == "periodic" and self.period == 1

    @property
    def display(self) -> str:
        name = LABELS.get(self.algorithm, self.algorithm)
        if self.arm == ARM_SAFE:
            name += " safe arm"
        shown = f"{name} [{self.setting}]" if self.setting else name
        return f"{shown} (= always)" if self.same_as_always else shown


def grid_methods(budget: str = "paper") -> dict[str, GridMethod]:
    """label -> method, for every method ``table_one_runs`` and ``robust_runs`` plan under
    ``budget`` (the short budget's labels differ: they name its smaller start sets)."""
    methods: dict[str, GridMethod] = {}
    for planned in (*table_one_runs(budget, 1), *robust_runs(budget, 1)):
        config = planned.config
        parts = method_parts(config.algorithm, config.model_dump(mode="json"))
        label = parts["method"] or config.algorithm
        arm = ""
        if config.algorithm in TABLE_ONE_LEARNERS:
            arm = ARM_SAFE if SAFE_ARM_TAG in planned.tags else ARM_PAPER
        hyper = config.hyperparameters
        period = hyper.get("period_steps")
        methods.setdefault(
            label,
            GridMethod(
                label,
                config.algorithm,
                parts["baseline_setting"] or "",
                arm,
                str(hyper.get("variant") or ""),
                int(period) if period is not None else None,
            ),
        )
    return methods


# --- export --------------------------------------------------------------------------------------


def _download(client: httpx.Client, path: str, params: Mapping[str, int]) -> pd.DataFrame:
    response = client.get(path, params=dict(params))
    response.raise_for_status()
    return pd.read_csv(io.BytesIO(response.content), dtype=str, keep_default_na=False)


def export_csvs(client: httpx.Client, sweeps: Sequence[int], directory: Path) -> tuple[Path, Path]:
    """Download runs.csv and evaluation_episodes.csv of ``sweeps`` (concatenated) into ``directory``.

    ``client`` has the server's base URL. Cells are copied as text, so the files hold exactly
    what the server sent. Also writes ``run_configs.json`` (``export_run_configs``) beside them,
    so that rendering needs the files only. Returns the paths of (runs.csv,
    evaluation_episodes.csv).
    """
    if not sweeps:
        raise ValueError("sweeps: give at least one sweep id")
    runs = [
        _download(client, "/api/runs.csv", {"sweep_id": sweep, "limit": EXPORT_LIMIT})
        for sweep in sweeps
    ]
    episodes = [
        _download(client, "/api/evaluation_episodes.csv", {"sweep_id": sweep}) for sweep in sweeps
    ]
    directory.mkdir(parents=True, exist_ok=True)
    paths = (directory / RUNS_CSV, directory / EPISODES_CSV)
    for frames, path in zip((runs, episodes), paths, strict=True):
        pd.concat(frames, ignore_index=True).to_csv(path, index=False)
    export_run_configs(client, load_runs(paths[0]), directory / RUN_CONFIGS_JSON)
    return paths


def methods_of(runs: pd.DataFrame) -> dict[str, GridMethod]:
    """The grid methods of the paper budget; those of the short budget for an export of a short
    (smoke) grid, whose runs carry none of the paper budget's labels."""
    paper = grid_methods()
    if runs.empty or runs["method"].isin(paper).any():
        return paper
    short = grid_methods("short")
    return short if runs["method"].isin(short).any() else paper


def config_run_ids(runs: pd.DataFrame) -> list[int]:
    """The runs whose configs the report needs: with a safe-arm run among ``runs``, every
    succeeded learner run (either arm) at ``ROBUST_RHO_C``, one of which may be the best learned
    configuration; none otherwise."""
    methods = methods_of(runs)
    arms = runs["method"].map(lambda m: methods[m].arm if m in methods else "")
    done = runs["status"] == SUCCEEDED
    if not (done & (arms == ARM_SAFE)).any():
        return []
    at_rho = runs["rho_c"].map(lambda r: any(math.isclose(r, x) for x in ROBUST_RHO_C))
    chosen = runs[done & arms.isin(ARMS) & at_rho]
    return sorted({int(i) for i in chosen["id"].dropna()})


def _test_guard_solves(evaluation: Any) -> dict[str, float]:
    """model -> mean guard-forced solves per test episode, from a run's ``evaluation`` JSON."""
    models = evaluation.get("models") if isinstance(evaluation, dict) else None
    found: dict[str, float] = {}
    for model, sets in (models or {}).items():
        value = (sets or {}).get(SET_TEST, {}).get("guard_solves")
        if isinstance(value, int | float) and math.isfinite(value):
            found[str(model)] = float(value)
    return found


def export_run_configs(client: httpx.Client, runs: pd.DataFrame, path: Path) -> Path:
    """Write ``run_configs.json``: for each run of ``config_run_ids`` (GET /api/runs/{id}) its
    name, sweep, config and test-start guard solves per model; ``{}`` without safe-arm runs, so
    no configs of an earlier export stay behind."""
    entries: dict[str, dict[str, Any]] = {}
    for run_id in config_run_ids(runs):
        response = client.get(f"/api/runs/{run_id}")
        response.raise_for_status()
        body = response.json()
        entries[str(run_id)] = {
            "name": body.get("name"),
            "sweep_id": body.get("sweep_id"),
            "config": body.get("config"),
            "guard_solves": _test_guard_solves(body.get("evaluation")),
        }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(entries, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    return path


def load_run_configs(path: Path) -> dict[int, dict[str, Any]]:
    """``run_configs.json`` by run id; empty when the file does not exist."""
    if not path.exists():
        return {}
    raw = json.loads(path.read_text(encoding="utf-8"))
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: must be a JSON object of run id -> entry")
    return {int(key): value for key, value in raw.items() if isinstance(value, dict)}


# --- loading -------------------------------------------------------------------------------------


def _typed(frame: pd.DataFrame, numeric: Iterable[str], text: Iterable[str]) -> pd.DataFrame:
    """``frame`` with every expected column present: numbers (NaN for NULL) and strings."""
    frame = frame.copy()
    for column in numeric:
        if column in frame:
            frame[column] = pd.to_numeric(frame[column], errors="coerce").astype(float)
        else:
            frame[column] = pd.Series(np.nan, index=frame.index, dtype=float)
    for column in text:
        frame[column] = frame[column].astype(str) if column in frame else ""
    return frame


def _method_from_name(name: str) -> str:
    """The method label of a planned name "<method label> rho_c=<rho_c> seed=<seed>"."""
    return name.split(" rho_c=", 1)[0]


def load_runs(path: Path) -> pd.DataFrame:
    """runs.csv, typed; ``method`` falls back to the planned name where the column is empty."""
    runs = _typed(pd.read_csv(path, dtype=str, keep_default_na=False), RUN_NUMERIC, RUN_TEXT)
    missing = runs["method"] == ""
    runs.loc[missing, "method"] = [_method_from_name(n) for n in runs.loc[missing, "name"]]
    return runs


def load_episodes(path: Path) -> pd.DataFrame:
    """evaluation_episodes.csv, typed, with only each run's latest attempt."""
    raw = pd.read_csv(path, dtype=str, keep_default_na=False) if path.exists() else pd.DataFrame()
    episodes = _typed(raw, EPISODE_NUMERIC, EPISODE_TEXT)
    episodes["attempt"] = episodes["attempt"].fillna(0.0)
    latest = episodes.groupby("run_id")["attempt"].transform("max")
    return episodes[episodes["attempt"] == latest].reset_index(drop=True)


def deduplicate(runs: pd.DataFrame) -> pd.DataFrame:
    """The succeeded runs of ``runs``, one per run name.

    A planned run's name is its cell (method, rho_c, seed), so the same name in two sweeps is
    the same config run twice: the Table I and the robust grid both plan the calibrated
    baselines at rho_c 0.001 and 0.01, which are deterministic. Counting both would give those
    baselines twice the weight (two "seeds", every episode twice). Rule: keep the run of the
    lowest sweep id (the sweep that planned the cell first), then of the lowest run id; runs
    without a sweep come last. Runs without a name are all kept.
    """
    done = runs[runs["status"] == SUCCEEDED]
    order = done.assign(_sweep=done["sweep_id"].fillna(math.inf)).sort_values(["_sweep", "id"])
    named = order[order["name"] != ""].drop_duplicates("name", keep="first")
    kept = pd.concat([named, order[order["name"] == ""]]).drop(columns="_sweep")
    return kept.sort_index()


@dataclass(frozen=True)
class ReportData:
    """Every row of runs.csv, the succeeded Table I and robust grid runs, their episodes."""

    runs: pd.DataFrame  # all rows, every status, every sweep (completeness, timing)
    grid: pd.DataFrame  # succeeded grid runs, one per name (``deduplicate``), with setting, arm
    episodes: pd.DataFrame  # episodes of ``grid`` runs, with method, algorithm, arm, rho_c, seed
    methods: dict[str, GridMethod]
    done: pd.DataFrame  # every succeeded run, one per name (``deduplicate``)
    configs: dict[int, dict[str, Any]] = field(default_factory=dict)  # run_configs.json


def prepare(
    runs: pd.DataFrame, episodes: pd.DataFrame, configs: Mapping[int, dict[str, Any]] | None = None
) -> ReportData:
    methods = methods_of(runs)
    done = deduplicate(runs)
    grid = done[done["method"].isin(methods)].copy()
    grid["setting"] = [methods[m].setting for m in grid["method"]]
    grid["arm"] = [methods[m].arm for m in grid["method"]]
    joined = episodes.merge(
        grid[["id", "method", "algorithm", "arm", "rho_c", "seed"]],
        left_on="run_id",
        right_on="id",
        how="inner",
    )
    return ReportData(
        runs=runs,
        grid=grid,
        episodes=joined,
        methods=methods,
        done=done,
        configs=dict(configs or {}),
    )


# --- statistics (pure) ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Spread:
    """Mean, sample std (NaN for one value), median and quartiles of some values."""

    n: int
    mean: float
    std: float
    median: float
    q25: float
    q75: float


def summarize(values: Iterable[float]) -> Spread:
    array = np.asarray(list(values), dtype=float)
    if array.size == 0:
        nan = float("nan")
        return Spread(0, nan, nan, nan, nan, nan)
    q25, median, q75 = np.percentile(array, [25, 50, 75])
    std = float(array.std(ddof=1)) if array.size > 1 else float("nan")
    return Spread(int(array.size), float(array.mean()), std, float(median), float(q25), float(q75))


def outcome_counts(outcomes: Iterable[str]) -> tuple[int, int, int]:
    """(ok, off_path, left_band) counts; an unknown outcome raises ``ValueError``."""
    counts = dict.fromkeys(OUTCOMES, 0)
    for outcome in outcomes:
        if outcome not in counts:
            raise ValueError(f"outcome: {outcome!r} is not one of {', '.join(OUTCOMES)}")
        counts[outcome] += 1
    ok, off_path, left_band = (counts[name] for name in OUTCOMES)
    return ok, off_path, left_band


def choose_by_validation(validation_costs: Mapping[str, float]) -> str | None:
    """The key with the lowest finite validation cost (ties: the first key in sorted order)."""
    finite = [(cost, key) for key, cost in validation_costs.items() if math.isfinite(cost)]
    return min(finite)[1] if finite else None


def paired_costs(learner: pd.DataFrame, baseline: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """(seeds x starts) learner costs and the baseline's costs on the same starts.

    ``learner`` rows: ``run_id``, ``index``, ``cost`` (one run per seed); ``baseline`` rows:
    ``index``, ``cost`` (averaged per index if it has several runs). Only starts that every
    learner seed and the baseline were scored on are kept, in index order.
    """
    table = learner.pivot_table(index="run_id", columns="index", values="cost", aggfunc="mean")
    base = baseline.groupby("index")["cost"].mean()
    common = sorted(i for i in table.columns if i in base.index and table[i].notna().all())
    return table[common].to_numpy(dtype=float), base.loc[common].to_numpy(dtype=float)


@dataclass(frozen=True)
class PairedDifference:
    """Mean over starts of (learner's mean over seeds - baseline) and its bootstrap interval."""

    mean: float
    low: float
    high: float
    n_seeds: int
    n_starts: int

    @property
    def excludes_zero(self) -> bool:
        return self.high < 0.0 or self.low > 0.0


def paired_bootstrap(
    costs: np.ndarray,
    baseline: np.ndarray,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> PairedDifference:
    """d_i = mean_s costs[s, i] - baseline[i]; mean d and a two-level bootstrap interval.

    Each resample draws seeds with replacement, then starts with replacement, and takes the
    mean paired difference over the drawn starts of the drawn seeds' mean; the interval is the
    central ``CONFIDENCE`` percentile interval of the resampled means. A fresh generator seeded
    with ``seed`` makes every interval reproducible and independent of the others.
    """
    costs = np.asarray(costs, dtype=float)
    baseline = np.asarray(baseline, dtype=float)
    if costs.ndim != 2 or costs.shape[0] == 0 or costs.shape[1] == 0:
        raise ValueError("costs: need a (seeds, starts) array with at least one of each")
    if baseline.shape != (costs.shape[1],):
        raise ValueError("baseline: one cost per start of costs")
    n_seeds, n_starts = costs.shape
    rng = np.random.default_rng(seed)
    seeds = rng.integers(0, n_seeds, size=(resamples, n_seeds))
    starts = rng.integers(0, n_starts, size=(resamples, n_starts))
    per_start = costs[seeds].mean(axis=1)  # (resamples, starts): mean over the drawn seeds
    drawn = np.take_along_axis(per_start, starts, axis=1) - baseline[starts]
    tail = 100.0 * (1.0 - CONFIDENCE) / 2.0
    low, high = np.percentile(drawn.mean(axis=1), [tail, 100.0 - tail])
    mean = float((costs.mean(axis=0) - baseline).mean())
    return PairedDifference(mean, float(low), float(high), n_seeds, n_starts)


# --- aggregation over the grid -------------------------------------------------------------------


@dataclass(frozen=True)
class PolicyStats:
    """A method's (one model's) episodes on one set at one rho_c."""

    name: str
    method: str
    model: str
    learner: bool
    seeds: int
    cost: Spread  # over seeds (x0, per-seed means) or over every episode (pooled)
    outcomes: tuple[int, int, int]
    a_f: float
    e_mpc: float

    @property
    def episodes(self) -> int:
        return sum(self.outcomes)


def policy_stats(name: str, rows: pd.DataFrame, per_seed: bool, learner: bool) -> PolicyStats:
    """Stats of the episodes ``rows`` of one method and model; ``per_seed``: spread of run means."""
    costs = rows.groupby("run_id")["cost"].mean() if per_seed else rows["cost"]
    return PolicyStats(
        name=name,
        method=str(rows["method"].iloc[0]),
        model=str(rows["model"].iloc[0]),
        learner=learner,
        seeds=int(rows["run_id"].nunique()),
        cost=summarize(costs),
        outcomes=outcome_counts(rows["outcome"]),
        a_f=float(rows["A_f"].mean()),
        e_mpc=float(rows["E_mpc"].mean()),
    )


def _episodes(data: ReportData, set_name: str, rho_c: float) -> pd.DataFrame:
    e = data.episodes
    return e[(e["set"] == set_name) & np.isclose(e["rho_c"], rho_c)]


@dataclass(frozen=True)
class Calibration:
    """The baselines of one rho_c chosen on validation starts (method labels, None if absent)."""

    rho_c: float
    validation: dict[str, float]  # method label -> mean validation_cost of its runs
    always: str | None
    periodic: str | None
    threshold: str | None
    guarded: str | None = None  # the best guarded threshold rule (variant tracking_error_or_steps)

    @property
    def calibrated(self) -> str | None:
        """The better of the best periodic and the best threshold, by validation cost."""
        pair = {m: self.validation[m] for m in (self.periodic, self.threshold) if m is not None}
        return choose_by_validation(pair)


def calibrate(data: ReportData, rho_c: float) -> Calibration:
    at_rho = data.grid[np.isclose(data.grid["rho_c"], rho_c)]
    validation = {
        str(m): float(v) for m, v in at_rho.groupby("method")["validation_cost"].mean().items()
    }

    def best(algorithm: str, variant: str | None = None) -> str | None:
        labels = {
            m
            for m in at_rho.loc[at_rho["algorithm"] == algorithm, "method"]
            if variant is None or data.methods[m].variant == variant
        }
        return choose_by_validation({m: validation[m] for m in labels})

    always = sorted(set(at_rho.loc[at_rho["algorithm"] == "always", "method"]))
    return Calibration(
        rho_c,
        validation,
        always[0] if always else None,
        best("periodic"),
        best("threshold"),
        best("threshold", GUARDED_VARIANT),
    )


def _rhos(data: ReportData) -> list[float]:
    present = {float(r) for r in data.grid["rho_c"]}
    return [r for r in TABLE_ONE_RHO_C if r in present] + sorted(present - set(TABLE_ONE_RHO_C))


def _is_learner(data: ReportData, method: str) -> bool:
    return data.methods[method].algorithm in TABLE_ONE_LEARNERS


def _display(data: ReportData, method: str, model: str = MODEL_FINAL) -> str:
    """ "PPO (final)", "PPO (selected)" for learners; "periodic [k3]" for baselines."""
    name = data.methods[method].display
    return f"{name} ({MODEL_LABELS[model]})" if _is_learner(data, method) else name


def _arm_method(data: ReportData, algorithm: str, arm: str) -> str | None:
    """The label of ``algorithm``'s learner in ``arm`` (None when no grid plans it)."""
    found = [
        label for label, m in data.methods.items() if m.algorithm == algorithm and m.arm == arm
    ]
    return found[0] if found else None


def _learner_methods(data: ReportData, arm: str = ARM_PAPER) -> list[str]:
    """The learners of one arm in ``TABLE_ONE_LEARNERS`` order (the Table I sections: paper)."""
    found = (_arm_method(data, a, arm) for a in TABLE_ONE_LEARNERS)
    return [m for m in found if m is not None]


def _baselines(data: ReportData, calibration: Calibration) -> list[str]:
    """always, the best period and the best threshold; the best period is left out when it is
    k1, which is always-triggering (shown once, as always)."""
    periodic = calibration.periodic
    if periodic is not None and calibration.always is not None:
        periodic = None if data.methods[periodic].same_as_always else periodic
    chosen = (calibration.always, periodic, calibration.threshold)
    return [m for m in chosen if m is not None]


def policies_at(
    data: ReportData, calibration: Calibration, set_name: str, per_seed: bool, models: Sequence[str]
) -> list[PolicyStats]:
    """Learners (each of ``models``) then always, best periodic and best threshold on a set."""
    rows = _episodes(data, set_name, calibration.rho_c)
    found: list[PolicyStats] = []
    for method in _learner_methods(data):
        for model in models:
            subset = rows[(rows["method"] == method) & (rows["model"] == model)]
            if len(subset):
                name = _display(data, method, model)
                found.append(policy_stats(name, subset, per_seed, learner=True))
    for method in _baselines(data, calibration):
        subset = rows[(rows["method"] == method) & (rows["model"] == MODEL_FINAL)]
        if len(subset):
            found.append(policy_stats(_display(data, method), subset, per_seed, learner=False))
    return found


@dataclass(frozen=True)
class Comparison:
    rho_c: float
    learner: str  # display name with model
    baseline: str  # display name
    reference: str  # "always" or "calibrated"
    difference: PairedDifference
    calibrated: bool = False  # against the calibrated baseline (also "always" when that is k1)


def _compare(
    data: ReportData, rows: pd.DataFrame, method: str, model: str, baseline: str
) -> PairedDifference | None:
    learner = rows[(rows["method"] == method) & (rows["model"] == model)]
    base = rows[(rows["method"] == baseline) & (rows["model"] == MODEL_FINAL)]
    if learner.empty or base.empty:
        return None
    costs, reference = paired_costs(learner, base)
    if costs.size == 0:
        return None
    return paired_bootstrap(costs, reference)


def comparisons(data: ReportData, calibration: Calibration) -> list[Comparison]:
    """Every learner (final, selected) against always and against the calibrated baseline."""
    rows = _episodes(data, SET_TEST, calibration.rho_c)
    calibrated = calibration.calibrated
    references = [("always", calibration.always, False), ("calibrated", calibrated, True)]
    if (
        calibrated is not None
        and calibration.always is not None
        and data.methods[calibrated].same_as_always
    ):
        # periodic k1 is always-triggering: one comparison, against always, stands for both
        references = [("always", calibration.always, True)]
    found = []
    for method in _learner_methods(data):
        for model in (MODEL_FINAL, MODEL_BEST):
            for reference, baseline, is_calibrated in references:
                if baseline is None:
                    continue
                difference = _compare(data, rows, method, model, baseline)
                if difference is not None:
                    found.append(
                        Comparison(
                            calibration.rho_c,
                            _display(data, method, model),
                            _display(data, baseline),
                            reference,
                            difference,
                            is_calibrated,
                        )
                    )
    return found


# --- formatting ----------------------------------------------------------------------------------


def _num(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "—"


def _mean_std(spread: Spread, digits: int = 3) -> str:
    if spread.n > 1:
        return f"{_num(spread.mean, digits)} ± {_num(spread.std, digits)}"
    return _num(spread.mean, digits)


def _median_iqr(spread: Spread) -> str:
    return f"{_num(spread.median)} [{_num(spread.q25)}, {_num(spread.q75)}]"


def _outcomes(stats: PolicyStats) -> str:
    ok, off_path, left_band = stats.outcomes
    return f"{ok}/{off_path}/{left_band} of {stats.episodes}"


def _interval(difference: PairedDifference) -> str:
    return f"[{difference.low:+.4f}, {difference.high:+.4f}]"


def _or_no_runs(lines: list[str]) -> list[str]:
    return lines if lines else ["No runs.", ""]


def claim(comparison: Comparison) -> str:
    """One claim, stated only where the interval excludes 0."""
    d = comparison.difference
    what = f"mean paired difference {d.mean:+.4f}, 95% interval {_interval(d)}"
    where = f"at rho_c={comparison.rho_c:g}"
    if d.high < 0.0:
        return f"{comparison.learner} is cheaper than {comparison.baseline} {where} ({what})."
    if d.low > 0.0:
        return f"{comparison.learner} costs more than {comparison.baseline} {where} ({what})."
    return (
        f"{comparison.learner} vs {comparison.baseline} {where}: no difference shown "
        f"(interval {_interval(d)} contains 0)."
    )


# --- sections ------------------------------------------------------------------------------------


def machine_line() -> str:
    """CPU model, cores, memory, OS, Python and package versions of this machine."""
    return machine_info(MACHINE_PACKAGES, load=False)


def _sweep_ids(runs: pd.DataFrame) -> list[int]:
    return sorted({int(s) for s in runs["sweep_id"].dropna()})


def has_tag(runs: pd.DataFrame, tag: str) -> pd.Series:
    """Per row of ``runs``: whether its tags (joined by ``TAG_SEPARATOR``) include ``tag``."""
    return runs["tags"].map(lambda tags: tag in str(tags).split(TAG_SEPARATOR)).astype(bool)


def _per_sweep(runs: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    groups = [(str(s), runs[runs["sweep_id"] == s]) for s in _sweep_ids(runs)]
    loose = runs[runs["sweep_id"].isna()]
    return groups + ([("none", loose)] if len(loose) else [])


def _paper_learners(data: ReportData) -> pd.DataFrame:
    """The Table I grid's learner runs (the paper arm)."""
    return data.grid[data.grid["arm"] == ARM_PAPER]


def _seed_range(data: ReportData) -> tuple[int, int]:
    """(min, max) seeds over every learner x rho_c cell of the grid (0 for an empty cell)."""
    learners = _paper_learners(data)
    counts = learners.groupby(["algorithm", "rho_c"])["seed"].nunique()
    cells = [int(counts.get((a, r), 0)) for a in TABLE_ONE_LEARNERS for r in TABLE_ONE_RHO_C]
    return min(cells), max(cells)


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
    lines = [f"Seeds per learner cell (learner x rho_c): {low}..{high}.", ""]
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
    for sweep, rows in _per_sweep(data.runs):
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
    "A run name that several sweeps plan (the calibrated baselines, which the Table I and the "
    "robust grid both plan at rho_c 0.001 and 0.01 with the same config; deterministic; and "
    "every run of a grid run again with `empc reproduce --rerun`) is one cell: the tables count "
    "one succeeded run of it, the one of the lowest sweep id (then the lowest run id)."
)


def _duplicate_sentence(data: ReportData) -> list[str]:
    succeeded = data.runs[(data.runs["status"] == SUCCEEDED) & (data.runs["name"] != "")]
    dropped = len(succeeded) - int(succeeded["name"].nunique())
    if dropped == 0:
        return []
    return [
        f"{DEDUPLICATION_RULE} Left out as duplicates: {dropped} succeeded runs.",
        "",
        *_later_sweep_sentence(data),
    ]


def _later_sweep_sentence(data: ReportData) -> list[str]:
    """Counted runs of a later sweep whose name an earlier sweep planned but never finished
    (a rerun filling a cell the first sweep left open), per sweep."""
    named = data.runs[data.runs["name"] != ""]
    first_sweep = named["sweep_id"].fillna(math.inf).groupby(named["name"]).min()
    kept = data.done[data.done["name"] != ""]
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


def start_count(data: ReportData, set_name: str) -> int:
    """Starts per episode set in the exported episodes (the short budget evaluates fewer); the
    grid's planned count where none are exported."""
    planned = GRID_VALIDATION_STARTS if set_name == SET_VALIDATION else GRID_TEST_STARTS
    indices = data.episodes.loc[data.episodes["set"] == set_name, "index"]
    return int(indices.max()) + 1 if len(indices) else planned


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
        "episodes counted. Spreads are sample standard deviations; IQR = [25th, 75th "
        "percentile].",
        "",
        "The results previously in this file were produced under the old protocol (greedy "
        "evaluation of every learner, x_bar rolled forward under the held input past the "
        "horizon, x0 episode only) and are superseded.",
        "",
    ]


def _paper_cells(algorithm: str, rho_c: float) -> str:
    paper = table_one_cell(algorithm, rho_c)
    return " | ".join(_num(v) for v in paper) if paper else "— | — | —"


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
                f"| {calibration.rho_c:g} | {stats.name} | {stats.seeds} | "
                f"{_mean_std(stats.cost)} | {_median_iqr(stats.cost)} | {_outcomes(stats)} | "
                f"{_num(stats.a_f)} | {_num(stats.e_mpc)} | "
                f"{_paper_cells(algorithm, calibration.rho_c)} | "
                f"{_action_selection(data, stats.method, calibration.rho_c)} |"
            )
    body = [
        "## Table I under the authors' protocol (x0, final model)",
        "",
        "The final model's x0 episode per run; n = seeds, mean ± std and median [IQR] over "
        "seeds, outcomes over the x0 episodes. Baselines: always-triggering, and the best period "
        "and threshold setting per rho_c chosen on validation starts (the setting in brackets). "
        "The paper's threshold row stands beside the calibrated threshold.",
        "",
        *lines,
        "",
    ]
    return body if len(lines) > 2 else [*body[:2], "No runs.", ""]


def robust_table(data: ReportData, calibrations: Sequence[Calibration]) -> list[str]:
    lines = [
        "| rho_c | policy | seeds | validation cost | test cost mean ± std | median [IQR] | "
        "outcomes | A_f | E_mpc |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for calibration in calibrations:
        models = (MODEL_FINAL, MODEL_BEST)
        for stats in policies_at(data, calibration, SET_TEST, False, models):
            validation = _set_cost(
                data, SET_VALIDATION, stats.method, stats.model, calibration.rho_c
            )
            lines.append(
                f"| {calibration.rho_c:g} | {stats.name} | {stats.seeds} | {_num(validation)} | "
                f"{_mean_std(stats.cost)} | {_median_iqr(stats.cost)} | {_outcomes(stats)} | "
                f"{_num(stats.a_f)} | {_num(stats.e_mpc)} |"
            )
    head = [
        "## Robust protocol: validation and test starts",
        "",
        f"Pooled over seeds x {start_count(data, SET_TEST)} test starts: mean ± std, median [IQR] and "
        "outcomes over every test episode; validation cost: the mean over seeds x "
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


def _set_cost(data: ReportData, set_name: str, method: str, model: str, rho_c: float) -> float:
    """Mean cost of a method's ``model`` episodes on a set at ``rho_c`` (NaN without any)."""
    rows = _episodes(data, set_name, rho_c)
    rows = rows[(rows["method"] == method) & (rows["model"] == model)]
    return float(rows["cost"].mean()) if len(rows) else float("nan")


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
                f"| {calibration.rho_c:g} | {_display(data, method)} | {_num(cost)} | "
                f"{_num(_set_cost(data, SET_TEST, method, MODEL_FINAL, calibration.rho_c))} | {mark} |"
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
        "| rho_c | learner | against | seeds | starts | mean d | 95% interval |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in found:
        d = c.difference
        lines.append(
            f"| {c.rho_c:g} | {c.learner} | {c.baseline} | {d.n_seeds} | {d.n_starts} | "
            f"{d.mean:+.4f} | {_interval(d)} |"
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
        "calibrated baseline is periodic k1 (the same policy).",
        "",
    ]
    if not found:
        return [*head, "No runs.", ""]
    claims = [f"- {claim(c)}" for c in found]
    return [*head, *lines, "", "### Claims", "", *claims, ""]


# --- the robust grid: safe arm vs paper arm -----------------------------------------------------


@dataclass(frozen=True)
class LearnerCell:
    """One learner x arm at one rho_c: its succeeded runs (one per seed, duplicates dropped)."""

    rho_c: float
    method: str
    algorithm: str
    arm: str
    run_ids: tuple[int, ...]  # in seed order
    seeds: tuple[int, ...]
    validation: float  # mean over seeds of the selected model's mean validation-start cost

    @property
    def name(self) -> str:
        return f"{LABELS.get(self.algorithm, self.algorithm)}, {self.arm} arm"


def has_safe_arm(data: ReportData) -> bool:
    return bool((data.grid["arm"] == ARM_SAFE).any())


def model_set_costs(episodes: pd.DataFrame, model: str, set_name: str) -> dict[int, float]:
    """run id -> mean cost of the run's ``model`` episodes on ``set_name``.

    The selected model's validation cost is this with ``MODEL_BEST`` and the validation set:
    the ``validation_cost`` column is the *final* model's (``worker.empc.evaluation``), so a
    choice among selected models never reads it.
    """
    rows = episodes[(episodes["model"] == model) & (episodes["set"] == set_name)]
    return {int(i): float(c) for i, c in rows.groupby("run_id")["cost"].mean().items()}


def learner_cells(data: ReportData, rho_c: float) -> list[LearnerCell]:
    """Every learner x arm with a succeeded run at ``rho_c`` (learner order, then arm)."""
    at_rho = data.grid[np.isclose(data.grid["rho_c"], rho_c)]
    validation = model_set_costs(data.episodes, MODEL_BEST, SET_VALIDATION)
    cells = []
    for algorithm in TABLE_ONE_LEARNERS:
        for arm in ARMS:
            method = _arm_method(data, algorithm, arm)
            rows = at_rho[at_rho["method"] == method].sort_values("seed")
            if method is None or rows.empty:
                continue
            ids = tuple(int(i) for i in rows["id"])
            costs = [validation[i] for i in ids if i in validation]
            cells.append(
                LearnerCell(
                    rho_c,
                    method,
                    algorithm,
                    arm,
                    ids,
                    tuple(int(seed) for seed in rows["seed"]),
                    float(np.mean(costs)) if costs else float("nan"),
                )
            )
    return cells


def best_learner_cell(cells: Sequence[LearnerCell]) -> LearnerCell | None:
    """The cell with the lowest mean validation cost of its selected model over its seeds; the
    test starts play no part (ties: the first method label in sorted order)."""
    chosen = choose_by_validation({c.method: c.validation for c in cells})
    return next((c for c in cells if c.method == chosen), None)


@dataclass(frozen=True)
class CellStats:
    """One model's final-evaluation episodes of some runs on the test starts."""

    seeds: int
    validation: float  # mean over runs of the model's mean validation-start cost
    per_seed: Spread  # of the runs' mean test costs
    pooled: Spread  # of every test episode's cost (seeds x test starts)
    outcomes: tuple[int, int, int]
    a_f: float
    e_mpc: float
    guard_solves: float  # mean guard-forced solves per test episode (NaN: not exported)

    @property
    def episodes(self) -> int:
        return sum(self.outcomes)


def _guard_solves(data: ReportData, run_ids: Sequence[int], model: str) -> float:
    """Mean over runs of the mean guard-forced solves per test episode of ``model``: from
    run_configs.json (the evaluation's per-model aggregate), else for the final model the
    ``guard_solves`` summary column (taken over the final model's test episodes)."""
    summary = data.grid.set_index("id")["guard_solves"]
    values = []
    for run_id in run_ids:
        value = (data.configs.get(run_id) or {}).get("guard_solves", {}).get(model)
        if value is None and model == MODEL_FINAL and run_id in summary.index:
            value = summary.loc[run_id]
        if value is not None and math.isfinite(float(value)):
            values.append(float(value))
    return float(np.mean(values)) if values else float("nan")


def cell_stats(data: ReportData, run_ids: Sequence[int], model: str) -> CellStats | None:
    """``model``'s test-start stats of ``run_ids`` (None without any test episode)."""
    episodes = data.episodes[data.episodes["run_id"].isin(run_ids)]
    test = episodes[(episodes["model"] == model) & (episodes["set"] == SET_TEST)]
    if test.empty:
        return None
    validation = model_set_costs(episodes, model, SET_VALIDATION)
    return CellStats(
        seeds=int(test["run_id"].nunique()),
        validation=float(np.mean(list(validation.values()))) if validation else float("nan"),
        per_seed=summarize(test.groupby("run_id")["cost"].mean()),
        pooled=summarize(test["cost"]),
        outcomes=outcome_counts(test["outcome"]),
        a_f=float(test["A_f"].mean()),
        e_mpc=float(test["E_mpc"].mean()),
        guard_solves=_guard_solves(data, run_ids, model),
    )


def _method_run_ids(data: ReportData, method: str, rho_c: float) -> list[int]:
    g = data.grid
    return [int(i) for i in g.loc[(g["method"] == method) & np.isclose(g["rho_c"], rho_c), "id"]]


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
        f"mean paired difference {d.mean:+.4f}, 95% interval {_interval(d)}, "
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
        f"{_count(seeds.get(rho_c, 0), 'seed')})"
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


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


@dataclass(frozen=True)
class RobustResult:
    """The robust comparison at one rho_c: the cells, the best one, the baselines."""

    rho_c: float
    cells: list[LearnerCell]
    best: LearnerCell | None
    calibration: Calibration


def robust_results(data: ReportData) -> list[RobustResult]:
    """Per ``ROBUST_RHO_C`` value; empty without safe-arm runs."""
    if not has_safe_arm(data):
        return []
    results = []
    for rho_c in ROBUST_RHO_C:
        cells = learner_cells(data, rho_c)
        results.append(RobustResult(rho_c, cells, best_learner_cell(cells), calibrate(data, rho_c)))
    return results


def goal_verdicts(data: ReportData, result: RobustResult) -> list[Verdict]:
    """The verdict on each goal line for ``result.best`` (its selected model, test starts)."""
    best, calibration = result.best, result.calibration
    if best is None:
        return []
    stats = cell_stats(data, best.run_ids, MODEL_BEST)
    rows = _episodes(data, SET_TEST, result.rho_c)

    def against(baseline: str | None) -> PairedDifference | None:
        return None if baseline is None else _compare(data, rows, best.method, MODEL_BEST, baseline)

    def named(what: str, baseline: str | None, chosen: bool = True) -> str:
        if baseline is None:
            return what
        how = "chosen on validation: " if chosen else ""
        return f"{what} ({how}{_display(data, baseline)})"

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
        f"{stats.seeds} | {_num(stats.validation)} | {_mean_std(stats.per_seed)} | "
        f"{_median_iqr(stats.pooled)} | {ok}/{off_path}/{left_band} of {stats.episodes} | "
        f"{_num(stats.a_f)} | {_num(stats.e_mpc)} | {_num(stats.guard_solves, 2)} |"
    )


def robust_grid_table(data: ReportData, result: RobustResult) -> list[str]:
    lines = [
        "| policy | arm | model | seeds | validation cost | test cost mean ± std (seeds) | "
        "median [IQR] (seeds x starts) | outcomes | A_f | E_mpc | guard solves | chosen |",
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
    calibration = result.calibration
    periodic = calibration.periodic
    baselines = [(calibration.always, "always")]
    if periodic is not None and data.methods[periodic].same_as_always:
        baselines[0] = (calibration.always, "always; also the best fixed period (k1)")
    else:
        baselines.append((periodic, "best fixed period (validation)"))
    baselines.append((calibration.guarded, "calibrated guarded threshold (validation)"))
    for method, role in baselines:
        if method is None:
            continue
        ids = _method_run_ids(data, method, result.rho_c)
        lines.append(
            f"| {_display(data, method)} | baseline | final | "
            f"{_stats_cells(cell_stats(data, ids, MODEL_FINAL))} {role} |"
        )
    return lines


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
        f"{_num(best.validation, 4)} over {len(best.seeds)} of {GOAL_SEEDS} seeds."
    )
    path, note = written.get(result.rho_c, (None, "not written"))
    if path is None:
        text += f" Its RunConfig is not written: {note}."
    else:
        link = _relative(path, output)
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
        "baselines chosen on validation starts: always-triggering, the best fixed period (k1..k8) "
        f"and the calibrated guarded threshold rule (the best {GUARDED_VARIANT} setting). "
        f"{DEDUPLICATION_RULE}",
        "",
        "Per learner x arm and model (*selected*: the checkpoint chosen on validation starts "
        f"during training; *final*: the last weights): seeds; validation cost, the mean over "
        f"seeds x {start_count(data, SET_VALIDATION)} validation starts of that model's cost; "
        "test cost mean "
        "± std over the seeds' means and median [IQR] over every episode of seeds x "
        f"{start_count(data, SET_TEST)} test starts; outcomes ok/off_path/left_band over those "
        "episodes; "
        "mean A_f, E_mpc and guard-forced solves per test episode (— where not exported).",
        "",
        "The best learned configuration of each rho_c is the cell whose selected model has the "
        "lowest mean validation cost; test starts only score it. Its goal lines, on its selected "
        "model's test episodes, paired by test start with each baseline (difference = learner - "
        "baseline, two-level bootstrap as in the paired differences above): *met*, *not met: "
        "by* the amount missing, or *not measured* with the reason; *provisional* while the "
        f"configuration has fewer than {GOAL_SEEDS} seeds.",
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
    return lines


def _in_short_line(
    rho_c: float, policies: Sequence[PolicyStats], found: Sequence[Comparison]
) -> str:
    overall = min(policies, key=lambda p: p.cost.mean)
    text = f"- **rho_c = {rho_c:g}**: lowest test cost {overall.name} ({_num(overall.cost.mean)})"
    learners = [p for p in policies if p.learner]
    if not learners:
        return text + "; no learner runs."
    best = min(learners, key=lambda p: p.cost.mean)
    text += f"; best learner {best.name} ({_num(best.cost.mean)})"
    against = [c for c in found if c.calibrated]
    if not against:
        return text + "; no calibrated baseline to compare with."
    winners = [c for c in against if c.difference.high < 0.0]
    if winners:
        names = ", ".join(f"{c.learner} ({_interval(c.difference)})" for c in winners)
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
            f"(interval {_interval(d)}; {side})"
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


def _figure_points(data: ReportData, rho_c: float) -> list[tuple[GridMethod, float, float]]:
    """(label, mean A_f, mean E_mpc) on the test starts: learners of both arms, periodic k1..k8,
    the threshold setting and the guarded threshold rule chosen on validation starts."""
    rows = _episodes(data, SET_TEST, rho_c)
    rows = rows[rows["model"] == MODEL_FINAL]
    calibration = calibrate(data, rho_c)
    methods = [*_learner_methods(data), *_learner_methods(data, ARM_SAFE)]
    methods += [
        label
        for label, m in data.methods.items()
        if m.algorithm == "periodic" and m.setting in {f"k{k}" for k in TABLE_ONE_PERIODS}
    ]
    for chosen in (calibration.threshold, calibration.guarded):
        if chosen is not None and chosen not in methods:  # the two may be the same setting
            methods.append(chosen)
    points = []
    for method in methods:
        subset = rows[rows["method"] == method]
        if len(subset):
            a_f, e_mpc = float(subset["A_f"].mean()), float(subset["E_mpc"].mean())
            points.append((data.methods[method], a_f, e_mpc))
    return points


def tradeoff_figure(data: ReportData, rhos: Sequence[float], path: Path) -> bool:
    """A_f vs E_mpc per rho_c panel (test starts, final model); False when there is no point."""
    panels = [(rho_c, _figure_points(data, rho_c)) for rho_c in rhos]
    panels = [(r, p) for r, p in panels if p]
    if not panels:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(panels), figsize=(4.5 * len(panels), 4.2), squeeze=False)
    for ax, (rho_c, points) in zip(axes[0], panels, strict=True):
        periodic = sorted((p for p in points if p[0].algorithm == "periodic"), key=lambda p: -p[1])
        if periodic:
            xs, ys = [p[1] for p in periodic], [p[2] for p in periodic]
            ax.plot(xs, ys, "k.-", lw=0.8, label="periodic k1..k8")
            for method, a_f, e_mpc in periodic:
                ax.annotate(method.setting, (a_f, e_mpc), fontsize=6, alpha=0.7)
        for method, a_f, e_mpc in points:
            if method.algorithm == "periodic":
                continue
            safe = method.arm == ARM_SAFE  # its display name says "safe arm"
            marker = "*" if method.algorithm == "threshold" else ("D" if safe else "o")
            ax.scatter([a_f], [e_mpc], marker=marker, s=30 if safe else 36, label=method.display)
        if all(p[2] > 0 for p in points):
            ax.set_yscale("log")
        ax.set_title(f"rho_c = {rho_c:g}")
        ax.set_xlabel("trigger frequency A_f")
        ax.set_ylabel("MPC cost E_mpc")
        ax.legend(fontsize=6)
    fig.suptitle("Test starts, final models: mean A_f vs mean E_mpc per method")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def figure_section(data: ReportData, rhos: Sequence[float], path: Path, link: str) -> list[str]:
    head = ["## Trade-off: A_f vs E_mpc", ""]
    if not tradeoff_figure(data, rhos, path):
        return [*head, "No runs.", ""]
    return [
        *head,
        "Mean over seeds and test starts per method (learners: final model, circles the paper "
        "arm, diamonds the robust grid's safe arm; every period k1..k8; the threshold setting "
        "and the guarded threshold rule chosen on validation starts); one panel per rho_c.",
        "",
        f"![A_f vs E_mpc]({link})",
        "",
    ]


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f}"


def sweep_grid(rows: pd.DataFrame) -> str:
    """The grid(s) a sweep's runs belong to, by their grid tags ("robust grid")."""
    tags = {tag for value in rows["tags"] for tag in str(value).split(TAG_SEPARATOR)}
    found = [label for tag, label in GRID_LABELS.items() if tag in tags]
    return ", ".join(found) or "—"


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
    algorithms = ", ".join(f"{a} {_minutes(float(s))}" for a, s in t.per_algorithm_s.items())
    return (
        f"| {t.sweep} | {t.grid} | {_minutes(t.worker_s)} | "
        f"{_minutes(t.span_s) if math.isfinite(t.span_s) else '—'} | "
        f"{_minutes(t.worker_s / REPORT_WORKERS)} | {algorithms or '—'} |"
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
    wall = f"; wall clock measured {_minutes(t.span_s)}" if math.isfinite(t.span_s) else ""
    verdict = (
        "**met**"
        if minutes <= TABLE_ONE_GOAL_MINUTES
        else f"**not met, by {minutes - TABLE_ONE_GOAL_MINUTES:.1f} minutes**"
    )
    return f"{goal}: {minutes:.1f} minutes{wall}: {verdict}."


def timing(runs: pd.DataFrame) -> list[str]:
    timings = [sweep_timing(sweep, rows) for sweep, rows in _per_sweep(runs)]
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


def other_runs(data: ReportData) -> list[str]:
    done = data.done[~data.done["method"].isin(data.methods)]
    lines = ["| method | rho_c | runs | summary cost mean ± std |", "|---|---|---|---|"]
    for (method, rho_c), rows in done.groupby(["method", "rho_c"]):
        lines.append(
            f"| {method} | {float(rho_c):g} | {len(rows)} | {_mean_std(summarize(rows['cost']))} |"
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
    sweeps = " ".join(f"--sweep {s}" for s in _sweep_ids(runs)) or "--sweep 1"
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


def render(
    runs_csv: Path,
    episodes_csv: Path,
    output: Path,
    machine: str,
    configs_json: Path | None = None,
) -> str:
    """The text of results.md; writes the figure to ``<output dir>/results/tradeoff.png`` and,
    with safe-arm runs, ``best_trigger_rho_<rho_c>.json`` beside it. ``configs_json``: the
    exported run configs (default: ``run_configs.json`` beside ``runs_csv``)."""
    configs = load_run_configs(configs_json or runs_csv.parent / RUN_CONFIGS_JSON)
    data = prepare(load_runs(runs_csv), load_episodes(episodes_csv), configs)
    rhos = _rhos(data)
    calibrations = [calibrate(data, rho_c) for rho_c in rhos]
    found = [c for calibration in calibrations for c in comparisons(data, calibration)]
    results_dir = output.parent / RESULTS_SUBDIR
    figure = results_dir / FIGURE
    robust = robust_results(data)
    written = write_best_triggers(data, robust, results_dir)
    lines = [
        "# Results: Table I reproduced",
        "",
        f"Generated by `empc report` from `{_relative(runs_csv, output)}` and "
        f"`{_relative(episodes_csv, output)}`; do not edit by hand.",
        "",
        f"Report generated on: {machine}",
        "",
        *completeness(data),
        *protocol(data),
        *in_short(data, calibrations, found, robust),
        *table_one(data, calibrations),
        *robust_table(data, calibrations),
        *paired_section(found),
        *robust_grid_section(data, robust, written, output),
        *figure_section(data, sorted(rhos), figure, f"{RESULTS_SUBDIR}/{FIGURE}"),
        *timing(data.runs),
        *other_runs(data),
        *regenerate(data.runs),
    ]
    return "\n".join(lines)


def _relative(path: Path, output: Path) -> str:
    try:
        return str(path.resolve().relative_to(output.resolve().parent))
    except ValueError:
        return str(path)


# --- command -------------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--api", help="Base URL of a running server to export the sweep(s) from.")
    parser.add_argument(
        "--sweep",
        type=int,
        action="append",
        default=[],
        help="Sweep id to export (with --api); repeat it to report several sweeps together.",
    )
    parser.add_argument(
        "--csv-dir",
        type=Path,
        help=f"Render from {RUNS_CSV}, {EPISODES_CSV} (and {RUN_CONFIGS_JSON}) already exported "
        "into this directory.",
    )
    parser.add_argument(
        "--output",
        type=Path,
        default=DEFAULT_OUTPUT,
        help=f"The report (default {DEFAULT_OUTPUT}); exports and the figure go to "
        f"{RESULTS_SUBDIR}/ beside it.",
    )
    parser.add_argument(
        "--timeout-s", type=float, default=120.0, help="HTTP timeout of each download (s)."
    )


def _csv_paths(args: argparse.Namespace) -> tuple[Path, Path]:
    if args.api:
        directory = args.output.parent / RESULTS_SUBDIR
        with httpx.Client(base_url=args.api, timeout=args.timeout_s) as client:
            return export_csvs(client, args.sweep, directory)
    return args.csv_dir / RUNS_CSV, args.csv_dir / EPISODES_CSV


def main(args: argparse.Namespace) -> int:
    if bool(args.api) == bool(args.csv_dir):
        print("empc report: give --api with --sweep, or --csv-dir", file=sys.stderr)
        return 2
    if args.api and not args.sweep:
        print("empc report: --sweep is required with --api", file=sys.stderr)
        return 2
    try:
        runs_csv, episodes_csv = _csv_paths(args)
    except httpx.HTTPError as error:
        print(f"empc report: export failed: {error}", file=sys.stderr)
        return 1
    if not runs_csv.exists():
        print(f"empc report: {runs_csv} does not exist", file=sys.stderr)
        return 2
    text = render(runs_csv, episodes_csv, args.output, machine_line())
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output}")
    return 0

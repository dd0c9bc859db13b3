"""From exported rows to cells: one run per name (``deduplicate``), the baselines calibrated
on validation starts, per-policy statistics, the paired comparisons and the robust grid's
learner x arm cells."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from worker.config.grids.planning import (
    GRID_TEST_STARTS,
    GRID_VALIDATION_STARTS,
    TABLE_ONE_LEARNERS,
)
from worker.config.grids.robust import ROBUST_RHO_C
from worker.config.grids.table_one import TABLE_ONE_RHO_C
from worker.config.sink import (
    MODEL_BEST,
    MODEL_FINAL,
    SET_TEST,
    SET_VALIDATION,
)
from worker.report.methods import (
    ARM_PAPER,
    ARM_SAFE,
    ARMS,
    GUARDED_VARIANT,
    LABELS,
    MODEL_LABELS,
    SUCCEEDED,
    GridMethod,
    methods_of,
    rerun_sweeps,
)
from worker.report.stats import (
    PairedDifference,
    Spread,
    choose_by_validation,
    outcome_counts,
    paired_bootstrap,
    paired_costs,
    summarize,
)


def deduplicate(runs: pd.DataFrame) -> pd.DataFrame:
    """The succeeded runs of ``runs``: one per run name, plus the replicates of a rerun.

    A planned run's name is its cell (method, rho_c, seed), so the same name in two sweeps is
    the same config run twice. Where another grid planned it (the Table I and the robust grid
    both plan the calibrated baselines at rho_c 0.001 and 0.01, which are deterministic), the
    copy is a duplicate: counting both would give those baselines twice the weight. Rule: keep
    the run of the lowest sweep id (the sweep that planned the cell first), then of the lowest
    run id; runs without a sweep come last. A rerun sweep's runs (``rerun_sweeps``: the grid
    run again, on whatever solver build it ran with) are another sample of the same method:
    each is kept as a replicate of its name. Column ``replicate`` numbers a name's kept runs
    0, 1, ... in that order. Runs without a name are all kept (replicate 0).
    """
    done = runs[runs["status"] == SUCCEEDED]
    order = done.assign(_sweep=done["sweep_id"].fillna(math.inf)).sort_values(["_sweep", "id"])
    named = order[order["name"] != ""]
    first = ~named["name"].duplicated(keep="first")
    named = named[first | named["sweep_id"].isin(rerun_sweeps(runs))]
    named = named.assign(replicate=named.groupby("name").cumcount())
    loose = order[order["name"] == ""].assign(replicate=0)
    return pd.concat([named, loose]).drop(columns="_sweep").sort_index()


def replicate_text(rows: pd.DataFrame) -> str:
    """How many seeds and replicates ``rows`` (runs or their episodes: ``run_id`` or ``id``,
    ``seed``) hold: "5" (one run per seed), "3 x 2" (two per seed), "3 x 1..2"."""
    ids = rows["run_id"] if "run_id" in rows else rows["id"]
    per_seed = ids.groupby(rows["seed"]).nunique()
    if per_seed.empty:
        return "0"
    low, high = int(per_seed.min()), int(per_seed.max())
    if high == 1:
        return str(len(per_seed))
    return f"{len(per_seed)} x {low}" if low == high else f"{len(per_seed)} x {low}..{high}"


@dataclass(frozen=True)
class ReportData:
    """Every row of runs.csv, the succeeded Table I and robust grid runs, their episodes."""

    runs: pd.DataFrame  # all rows, every status, every sweep (completeness, timing)
    grid: pd.DataFrame  # succeeded grid runs (``deduplicate``: replicates), with setting, arm
    episodes: pd.DataFrame  # episodes of ``grid`` runs, with method, algorithm, arm, rho_c, seed
    methods: dict[str, GridMethod]
    done: pd.DataFrame  # every succeeded run (``deduplicate``: one per name but replicates)
    configs: dict[int, dict[str, Any]] = field(default_factory=dict)  # run_configs.json
    # episodes of the succeeded runs of methods no Table I or robust grid plans (the headroom
    # grid's lookaheads and imitation learner), with method, algorithm, rho_c, seed and tags
    other_episodes: pd.DataFrame = field(default_factory=pd.DataFrame)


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
    other = episodes.merge(
        done.loc[
            ~done["method"].isin(methods), ["id", "method", "algorithm", "rho_c", "seed", "tags"]
        ],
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
        other_episodes=other,
    )


@dataclass(frozen=True)
class PolicyStats:
    """A method's (one model's) episodes on one set at one rho_c."""

    name: str
    method: str
    model: str
    learner: bool
    seeds: int  # runs: seeds x replicates
    cost: Spread  # over runs (x0, per-run means) or over every episode (pooled)
    outcomes: tuple[int, int, int]
    a_f: float
    e_mpc: float
    seed_means: Spread  # of the runs' mean costs: one value, so no std, for a single run
    count: str = ""  # ``replicate_text``: seeds (x replicates)

    @property
    def episodes(self) -> int:
        return sum(self.outcomes)


def policy_stats(name: str, rows: pd.DataFrame, per_seed: bool, learner: bool) -> PolicyStats:
    """Stats of the episodes ``rows`` of one method and model; ``per_seed``: spread of run means."""
    seed_means = rows.groupby("run_id")["cost"].mean()
    costs = seed_means if per_seed else rows["cost"]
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
        seed_means=summarize(seed_means),
        count=replicate_text(rows),
    )


def set_episodes(data: ReportData, set_name: str, rho_c: float) -> pd.DataFrame:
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
    # (family, method label) of every baseline family's rule chosen on validation starts:
    # always, the best fixed period, the best threshold of each variant (the guarded one too)
    rules: tuple[tuple[str, str], ...] = ()

    @property
    def calibrated(self) -> str | None:
        """The better of the best periodic and the best threshold, by validation cost."""
        pair = {m: self.validation[m] for m in (self.periodic, self.threshold) if m is not None}
        return choose_by_validation(pair)

    @property
    def best_rule(self) -> str | None:
        """The best calibrated rule over every family: the lowest validation cost of ``rules``."""
        return choose_by_validation({m: self.validation[m] for _, m in self.rules})

    def families_of(self, method: str) -> list[str]:
        """The families whose chosen rule ``method`` is (k1 is both always and a period)."""
        return [family for family, m in self.rules if m == method]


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
    rules: list[tuple[str, str | None]] = [
        (FAMILY_ALWAYS, always[0] if always else None),
        (FAMILY_PERIOD, best("periodic")),
    ]
    variants = dict.fromkeys(m.variant for m in data.methods.values() if m.algorithm == "threshold")
    rules += [(threshold_family(variant), best("threshold", variant)) for variant in variants]
    return Calibration(
        rho_c,
        validation,
        always[0] if always else None,
        best("periodic"),
        best("threshold"),
        best("threshold", GUARDED_VARIANT),
        tuple((family, m) for family, m in rules if m is not None),
    )


def as_rule(data: ReportData, calibration: Calibration, method: str) -> str:
    """``method``, or always-triggering for periodic k1 (the same policy, one comparison)."""
    if calibration.always is not None and data.methods[method].same_as_always:
        return calibration.always
    return method


FAMILY_ALWAYS = "always"
FAMILY_PERIOD = "fixed period"


def threshold_family(variant: str) -> str:
    """The family name of a threshold variant's rules."""
    if variant == GUARDED_VARIANT:
        return f"guarded threshold ({variant})"
    return f"threshold ({variant})"


def guard_only_rule(data: ReportData, max_steps: int, max_error_m: float) -> str | None:
    """The baseline that never asks for a solve beyond a guard's: the guarded threshold rule with
    the guard's own settings (solve once ``max_steps`` steps passed, or when e^2 exceeds
    ``max_error_m``^2: the guard's |e| >= ``max_error_m``). None when no grid plans it."""
    for label, m in data.methods.items():
        if (
            m.variant == GUARDED_VARIANT
            and m.max_steps == max_steps
            and m.threshold is not None
            and math.isclose(m.threshold, max_error_m**2)
        ):
            return label
    return None


def rho_values(data: ReportData) -> list[float]:
    present = {float(r) for r in data.grid["rho_c"]}
    return [r for r in TABLE_ONE_RHO_C if r in present] + sorted(present - set(TABLE_ONE_RHO_C))


def _is_learner(data: ReportData, method: str) -> bool:
    return data.methods[method].algorithm in TABLE_ONE_LEARNERS


def display_name(data: ReportData, method: str, model: str = MODEL_FINAL) -> str:
    """ "PPO (final)", "PPO (selected)" for learners; "periodic [k3]" for baselines."""
    name = data.methods[method].display
    return f"{name} ({MODEL_LABELS[model]})" if _is_learner(data, method) else name


def _arm_method(data: ReportData, algorithm: str, arm: str) -> str | None:
    """The label of ``algorithm``'s learner in ``arm`` (None when no grid plans it)."""
    found = [
        label for label, m in data.methods.items() if m.algorithm == algorithm and m.arm == arm
    ]
    return found[0] if found else None


def learner_methods(data: ReportData, arm: str = ARM_PAPER) -> list[str]:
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
    rows = set_episodes(data, set_name, calibration.rho_c)
    found: list[PolicyStats] = []
    for method in learner_methods(data):
        for model in models:
            subset = rows[(rows["method"] == method) & (rows["model"] == model)]
            if len(subset):
                name = display_name(data, method, model)
                found.append(policy_stats(name, subset, per_seed, learner=True))
    for method in _baselines(data, calibration):
        subset = rows[(rows["method"] == method) & (rows["model"] == MODEL_FINAL)]
        if len(subset):
            found.append(policy_stats(display_name(data, method), subset, per_seed, learner=False))
    return found


@dataclass(frozen=True)
class Comparison:
    rho_c: float
    learner: str  # display name with model
    baseline: str  # display name
    reference: str  # "always" or "calibrated"
    difference: PairedDifference
    calibrated: bool = False  # against the calibrated baseline (also "always" when that is k1)
    # the paired costs (learner seeds x starts, baseline per start): an interval at another
    # level (the Holm adjustment of "In short") uses the same resamples
    pair: tuple[np.ndarray, np.ndarray] | None = field(default=None, compare=False, repr=False)


def paired_arrays(
    rows: pd.DataFrame, method: str, model: str, baseline: str
) -> tuple[np.ndarray, np.ndarray] | None:
    """``paired_costs`` of ``method``'s ``model`` episodes among ``rows`` and ``baseline``'s
    final-model episodes; None when either has none or no start is shared."""
    learner = rows[(rows["method"] == method) & (rows["model"] == model)]
    base = rows[(rows["method"] == baseline) & (rows["model"] == MODEL_FINAL)]
    if learner.empty or base.empty:
        return None
    costs, reference = paired_costs(learner, base)
    return None if costs.size == 0 else (costs, reference)


def comparisons(data: ReportData, calibration: Calibration) -> list[Comparison]:
    """Every learner (final, selected) against always and against the calibrated baseline."""
    rows = set_episodes(data, SET_TEST, calibration.rho_c)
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
    for method in learner_methods(data):
        for model in (MODEL_FINAL, MODEL_BEST):
            for reference, baseline, is_calibrated in references:
                if baseline is None:
                    continue
                pair = paired_arrays(rows, method, model, baseline)
                if pair is not None:
                    found.append(
                        Comparison(
                            calibration.rho_c,
                            display_name(data, method, model),
                            display_name(data, baseline),
                            reference,
                            paired_bootstrap(*pair),
                            is_calibrated,
                            pair,
                        )
                    )
    return found


def sweep_ids(runs: pd.DataFrame) -> list[int]:
    return sorted({int(s) for s in runs["sweep_id"].dropna()})


def per_sweep(runs: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    groups = [(str(s), runs[runs["sweep_id"] == s]) for s in sweep_ids(runs)]
    loose = runs[runs["sweep_id"].isna()]
    return groups + ([("none", loose)] if len(loose) else [])


def paper_learners(data: ReportData) -> pd.DataFrame:
    """The Table I grid's learner runs (the paper arm)."""
    return data.grid[data.grid["arm"] == ARM_PAPER]


def start_count(data: ReportData, set_name: str) -> int:
    """Starts per episode set in the exported episodes (the short budget evaluates fewer); the
    grid's planned count where none are exported."""
    planned = GRID_VALIDATION_STARTS if set_name == SET_VALIDATION else GRID_TEST_STARTS
    indices = data.episodes.loc[data.episodes["set"] == set_name, "index"]
    return int(indices.max()) + 1 if len(indices) else planned


def set_cost(data: ReportData, set_name: str, method: str, model: str, rho_c: float) -> float:
    """Mean cost of a method's ``model`` episodes on a set at ``rho_c`` (NaN without any)."""
    rows = set_episodes(data, set_name, rho_c)
    rows = rows[(rows["method"] == method) & (rows["model"] == model)]
    return float(rows["cost"].mean()) if len(rows) else float("nan")


@dataclass(frozen=True)
class LearnerCell:
    """One learner x arm at one rho_c: its succeeded runs (per seed, its replicates)."""

    rho_c: float
    method: str
    algorithm: str
    arm: str
    run_ids: tuple[int, ...]  # in seed order, then replicate order
    seeds: tuple[int, ...]  # each run's seed
    validation: float  # mean over runs of the selected model's mean validation-start cost

    @property
    def name(self) -> str:
        return f"{LABELS.get(self.algorithm, self.algorithm)}, {self.arm} arm"

    @property
    def seed_count(self) -> int:
        return len(set(self.seeds))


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
            rows = at_rho[at_rho["method"] == method].sort_values(["seed", "replicate"])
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

    seeds: int  # runs: seeds x replicates
    validation: float  # mean over runs of the model's mean validation-start cost
    per_seed: Spread  # of the runs' mean test costs
    pooled: Spread  # of every test episode's cost (seeds x test starts)
    outcomes: tuple[int, int, int]
    a_f: float
    e_mpc: float
    guard_solves: float  # mean guard-forced solves per test episode (NaN: not exported)
    count: str = ""  # ``replicate_text``: seeds (x replicates)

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
        count=replicate_text(test),
    )


def method_run_ids(data: ReportData, method: str, rho_c: float) -> list[int]:
    g = data.grid
    return [int(i) for i in g.loc[(g["method"] == method) & np.isclose(g["rho_c"], rho_c), "id"]]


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

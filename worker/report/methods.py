"""The grids' methods as the report names them: labels, arms, the planned settings, and
the constants the other modules share (statuses, tags, goal seeds)."""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from worker.config.grids.planning import DEFAULT_GRID_SEEDS, TABLE_ONE_LEARNERS, TABLE_ONE_TAG
from worker.config.grids.robust import ROBUST_RHO_C, ROBUST_TAG, SAFE_ARM_TAG, robust_runs
from worker.config.grids.table_one import table_one_runs
from worker.config.grids.tradeoff import TRADEOFF_RHO_C, TRADEOFF_TAG
from worker.config.methods import method_parts
from worker.config.sink import (
    MODEL_BEST,
    MODEL_FINAL,
)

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
    threshold: float | None = None  # a threshold rule's threshold
    max_steps: int | None = None  # a guarded threshold rule's step bound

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
                float(hyper["threshold"]) if hyper.get("threshold") is not None else None,
                int(hyper["max_steps"]) if hyper.get("max_steps") is not None else None,
            ),
        )
    return methods


def methods_of(runs: pd.DataFrame) -> dict[str, GridMethod]:
    """The grid methods of the paper budget; those of the short budget for an export of a short
    (smoke) grid, whose runs carry none of the paper budget's labels."""
    paper = grid_methods()
    if runs.empty or runs["method"].isin(paper).any():
        return paper
    short = grid_methods("short")
    return short if runs["method"].isin(short).any() else paper


def has_tag(runs: pd.DataFrame, tag: str) -> pd.Series:
    """Per row of ``runs``: whether its tags (joined by ``TAG_SEPARATOR``) include ``tag``."""
    return runs["tags"].map(lambda tags: tag in str(tags).split(TAG_SEPARATOR)).astype(bool)


def sweep_grid(rows: pd.DataFrame) -> str:
    """The grid(s) a sweep's runs belong to, by their grid tags ("robust grid")."""
    tags = {tag for value in rows["tags"] for tag in str(value).split(TAG_SEPARATOR)}
    found = [label for tag, label in GRID_LABELS.items() if tag in tags]
    return ", ".join(found) or "—"


def rerun_sweeps(runs: pd.DataFrame) -> set[int]:
    """The sweeps that run a grid again: an earlier sweep (lower id) ran the same grid, by
    ``sweep_grid`` (``empc reproduce --rerun``). Sweeps of no known grid are never reruns."""
    seen: set[str] = set()
    found: set[int] = set()
    for sweep, rows in sorted(runs.dropna(subset=["sweep_id"]).groupby("sweep_id")):
        grid = sweep_grid(rows)
        if grid == "—":
            continue
        if grid in seen:
            found.add(int(sweep))
        seen.add(grid)
    return found

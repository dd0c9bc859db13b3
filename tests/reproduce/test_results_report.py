"""``empc report`` (worker.report) on synthetic CSVs whose every number is known.

The synthetic grid (``_grid``) has two rho_c values. Test start i has a difficulty
h_i = 0.01 * (i % 5) (mean 0.02) shared by every method, so paired differences are constants or
known +-0.05 alternations:

rho_c = 0: always 0.10 + h; periodic k2 (validation 0.10) 0.06 + h, k3 (validation 0.20)
0.03 + h, so the test cost would pick k3 and the validation cost picks k2; threshold
tracking_error=0.01 (validation 0.15) 0.30 + h, state_deviation=0.1 (validation 0.25) 0.02 + h.
PPO (2 seeds) final 0.08 + h and 0.094 + h, selected 0.20 + h; DDQN (1 seed) final
0.07 + h +- 0.05, selected 0.08 + h +- 0.05.

rho_c = 0.01: always 1.10 + h; periodic k2 (0.60) 0.60 + h, k3 (0.45) 0.45 + h; threshold
tracking_error=0.01 (0.40) 0.40 + h is the calibrated baseline; PPO final 0.50 + h and
0.52 + h, selected 0.30 + h and 0.32 + h; DDQN final 0.45 + h +- 0.05, selected the same.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pandas as pd
import pytest

from worker.cli import run as run_command
from worker.cli.main import SUBCOMMANDS, build_parser
from worker.cli.main import main as cli_main
from worker.config import RunConfig
from worker.config.grids.planning import (
    GRID_TEST_STARTS,
    GRID_VALIDATION_STARTS,
    TABLE_ONE_LEARNERS,
)
from worker.config.grids.robust import ROBUST_GUARD, ROBUST_RHO_C, SAFE_ARM_TAG, robust_runs
from worker.config.grids.table_one import TABLE_ONE_RHO_C, table_one_runs
from worker.config.methods import method_label
from worker.config.sink import SUMMARY_KEYS
from worker.report import (
    aggregation,
    command,
    figures,
    formatting,
    headroom,
    loading,
    methods,
    sections,
    stats,
    timing,
    verdicts,
)

ROOT = Path(__file__).resolve().parents[2]
MACHINE = "Test CPU, 2 cores, 4 GiB, Linux, Python 3.11; numpy 2"

RUN_COLUMNS = (
    "id",
    "name",
    "algorithm",
    "method",
    "status",
    "rho_c",
    "seed",
    "total_steps",
    *SUMMARY_KEYS,
    "action_selection",
    "tags",
    "sweep_id",
    "created_at",
    "started_at",
    "finished_at",
)
EPISODE_COLUMNS = (
    "run_id",
    "attempt",
    "model",
    "set",
    "index",
    "return",
    "cost",
    "A_f",
    "E_mpc",
    "mpc_solves",
    "mpc_time_s",
    "length",
    "outcome",
)
H = [0.01 * (i % 5) for i in range(GRID_TEST_STARTS)]
ALTERNATING = [0.05 if i % 2 == 0 else -0.05 for i in range(GRID_TEST_STARTS)]


def _method(algorithm: str, setting: str = "") -> str:
    return f"{algorithm}[{setting + ',' if setting else ''}v20t50]"


class Grid:
    """Builds runs.csv and evaluation_episodes.csv rows."""

    def __init__(self) -> None:
        self.runs: list[dict[str, Any]] = []
        self.episodes: list[dict[str, Any]] = []
        self.configs: dict[str, dict[str, Any]] = {}  # run_configs.json
        self.builds: dict[str, dict[str, str]] = {}  # the evaluation's solver build per run

    def run(
        self,
        algorithm: str,
        rho_c: float,
        *,
        setting: str = "",
        seed: int = 0,
        status: str = "succeeded",
        validation: float | None = None,
        wall_time_s: float = 60.0,
        sweep: int = 1,
        action_selection: str = "greedy",
        method: str | None = None,
        finished_at: str = "2026-01-01T01:00:00Z",
        tags: str = "table-i",
        summary: dict[str, float] | None = None,
    ) -> int:
        run_id = len(self.runs) + 1
        label = _method(algorithm, setting) if method is None else method
        self.runs.append(
            {
                "guard_solves": 0.0,
                **(summary or {}),
                "id": run_id,
                "name": f"{label or 'ddqn[k-obs,rand20]'} rho_c={rho_c:g} seed={seed}",
                "algorithm": algorithm,
                "method": label,
                "status": status,
                "rho_c": rho_c,
                "seed": seed,
                "total_steps": 100,
                "cost": 1.0,
                "wall_time_s": wall_time_s,
                "validation_cost": validation,
                "action_selection": action_selection,
                "tags": tags,
                "sweep_id": sweep,
                "created_at": "2026-01-01T00:00:00Z",
                "started_at": "2026-01-01T00:00:01Z",
                "finished_at": finished_at if status in ("succeeded", "failed") else "",
            }
        )
        return run_id

    def episodes_of(
        self,
        run_id: int,
        set_name: str,
        costs: list[float],
        *,
        model: str = "final",
        outcomes: list[str] | None = None,
        a_f: list[float] | None = None,
        attempt: int = 1,
    ) -> None:
        for index, cost in enumerate(costs):
            self.episodes.append(
                {
                    "run_id": run_id,
                    "attempt": attempt,
                    "model": model,
                    "set": set_name,
                    "index": index,
                    "return": -cost,
                    "cost": cost,
                    "A_f": 0.5 if a_f is None else a_f[index],
                    "E_mpc": cost,
                    "mpc_solves": 50,
                    "mpc_time_s": 0.1,
                    "length": 100,
                    "outcome": "ok" if outcomes is None else outcomes[index],
                }
            )

    def baseline(
        self,
        algorithm: str,
        rho_c: float,
        validation: float,
        test_offset: float,
        x0: float,
        setting: str = "",
        sweep: int = 1,
        tags: str = "table-i",
    ) -> int:
        run_id = self.run(
            algorithm, rho_c, setting=setting, validation=validation, sweep=sweep, tags=tags
        )
        self.episodes_of(run_id, "x0", [x0])
        self.episodes_of(run_id, "validation", [validation] * GRID_VALIDATION_STARTS)
        self.episodes_of(run_id, "test", [test_offset + h for h in H])
        return run_id

    def learner(
        self,
        algorithm: str,
        rho_c: float,
        seed: int,
        final: list[float],
        best: list[float],
        *,
        x0: float,
        validation: float,
        wall_time_s: float,
        action_selection: str,
        x0_outcome: str = "ok",
        x0_a_f: float = 0.5,
        test_outcomes: list[str] | None = None,
    ) -> int:
        run_id = self.run(
            algorithm,
            rho_c,
            seed=seed,
            validation=validation,
            wall_time_s=wall_time_s,
            action_selection=action_selection,
        )
        self.episodes_of(run_id, "x0", [x0], outcomes=[x0_outcome], a_f=[x0_a_f])
        self.episodes_of(run_id, "validation", [validation] * GRID_VALIDATION_STARTS)
        self.episodes_of(run_id, "test", final, outcomes=test_outcomes)
        self.episodes_of(run_id, "test", best, model="best")
        return run_id

    def write(self, directory: Path) -> tuple[Path, Path]:
        directory.mkdir(parents=True, exist_ok=True)
        runs = directory / loading.RUNS_CSV
        episodes = directory / loading.EPISODES_CSV
        pd.DataFrame(self.runs, columns=list(RUN_COLUMNS)).to_csv(runs, index=False)
        pd.DataFrame(self.episodes, columns=list(EPISODE_COLUMNS)).to_csv(episodes, index=False)
        (directory / loading.RUN_CONFIGS_JSON).write_text(json.dumps(self.configs))
        return runs, episodes


def _offset(base: float, noise: list[float] | None = None) -> list[float]:
    return [base + h + (noise[i] if noise else 0.0) for i, h in enumerate(H)]


def _grid() -> Grid:
    grid = Grid()
    # rho_c = 0
    always = grid.baseline("always", 0.0, 0.12, 0.10, 0.05)
    # an older attempt of the always run: must be ignored (only the latest attempt counts)
    grid.episodes_of(always, "test", [9.0] * GRID_TEST_STARTS, attempt=0)
    grid.baseline("periodic", 0.0, 0.10, 0.06, 0.07, setting="k2")
    grid.baseline("periodic", 0.0, 0.20, 0.03, 0.04, setting="k3")
    grid.baseline("threshold", 0.0, 0.15, 0.30, 0.30, setting="tracking_error=0.01")
    grid.baseline("threshold", 0.0, 0.25, 0.02, 0.01, setting="state_deviation=0.1")
    troubled = ["left_band"] * 3 + ["off_path"] * 2 + ["ok"] * (GRID_TEST_STARTS - 5)
    for seed, (final, x0, outcome, a_f, validation, outcomes) in enumerate(
        [(0.08, 0.1, "ok", 0.9, 0.11, None), (0.094, 0.3, "left_band", 0.7, 0.13, troubled)]
    ):
        grid.learner(
            "ppo",
            0.0,
            seed,
            _offset(final),
            _offset(0.20),
            x0=x0,
            x0_outcome=outcome,
            x0_a_f=a_f,
            validation=validation,
            wall_time_s=600.0,
            action_selection="sample",
            test_outcomes=outcomes,
        )
    ddqn_outcomes = [
        "left_band" if i % 10 == 0 else "off_path" if i % 10 == 5 else "ok"
        for i in range(GRID_TEST_STARTS)
    ]
    grid.learner(
        "ddqn",
        0.0,
        0,
        _offset(0.07, ALTERNATING),
        _offset(0.08, ALTERNATING),
        x0=0.2,
        validation=0.1,
        wall_time_s=300.0,
        action_selection="greedy",
        test_outcomes=ddqn_outcomes,
    )
    # rho_c = 0.01
    grid.baseline("always", 0.01, 1.12, 1.10, 1.05)
    grid.baseline("periodic", 0.01, 0.60, 0.60, 0.6, setting="k2")
    grid.baseline("periodic", 0.01, 0.45, 0.45, 0.5, setting="k3")
    grid.baseline("threshold", 0.01, 0.40, 0.40, 0.4, setting="tracking_error=0.01")
    grid.baseline("threshold", 0.01, 0.90, 0.90, 0.9, setting="state_deviation=0.1")
    for seed, (final, best) in enumerate([(0.50, 0.30), (0.52, 0.32)]):
        grid.learner(
            "ppo",
            0.01,
            seed,
            _offset(final),
            _offset(best),
            x0=0.6,
            validation=0.5,
            wall_time_s=600.0,
            action_selection="sample",
        )
    grid.learner(
        "ddqn",
        0.01,
        0,
        _offset(0.45, ALTERNATING),
        _offset(0.45, ALTERNATING),
        x0=0.5,
        validation=0.5,
        wall_time_s=300.0,
        action_selection="greedy",
    )
    # not succeeded: counted in the completeness table, left out of every other one
    grid.run("ppo", 0.0, seed=2, status="queued", wall_time_s=math.nan)
    failed = grid.run(
        "ppo", 0.0, seed=3, status="failed", wall_time_s=999.0, finished_at="2026-01-01T02:00:00Z"
    )
    grid.episodes_of(failed, "test", [0.0] * GRID_TEST_STARTS)
    # the extended grid's sweep: a method Table I does not plan; empty method column (old export)
    grid.run("ddqn", 0.01, sweep=2, method="", wall_time_s=120.0, tags="extended;learner")
    return grid


@pytest.fixture()
def rendered(tmp_path: Path) -> tuple[str, Path]:
    runs, episodes = _grid().write(tmp_path / "csv")
    output = tmp_path / "docs" / "results.md"
    return command.render(runs, episodes, output, MACHINE), output


def _section(text: str, title: str) -> str:
    start = text.index(f"## {title}")
    end = text.find("\n## ", start + 1)
    return text[start : end if end >= 0 else len(text)]


def _row(text: str, *cells: str) -> str:
    """The one table row that starts with ``cells``."""
    prefix = "| " + " | ".join(cells) + " |"
    rows = [line for line in text.splitlines() if line.startswith(prefix)]
    assert len(rows) == 1, f"{prefix!r}: {len(rows)} rows in\n{text}"
    return rows[0]


def test_claims_are_stated_only_where_the_interval_excludes_zero() -> None:
    def comparison(low: float, high: float) -> aggregation.Comparison:
        d = stats.PairedDifference((low + high) / 2, low, high, 5, 50)
        return aggregation.Comparison(0.01, "PPO (final)", "periodic [k3]", "calibrated", d)

    assert formatting.claim(comparison(-0.2, -0.1)).startswith(
        "PPO (final) is cheaper than periodic [k3] at rho_c=0.01"
    )
    assert formatting.claim(comparison(0.1, 0.2)).startswith(
        "PPO (final) costs more than periodic [k3] at rho_c=0.01"
    )
    assert formatting.claim(comparison(-0.1, 0.2)) == (
        "PPO (final) vs periodic [k3] at rho_c=0.01: no difference shown "
        "(interval [-0.1000, +0.2000] contains 0)."
    )


# --- calibration and the rendered report -------------------------------------------------------


def test_calibration_picks_by_validation_cost_not_test_cost(tmp_path: Path) -> None:
    runs, episodes = _grid().write(tmp_path)
    data = aggregation.prepare(loading.load_runs(runs), loading.load_episodes(episodes))
    at_zero = aggregation.calibrate(data, 0.0)
    # k3 and state_deviation=0.1 are cheaper on the test starts (and on x0): not chosen
    assert at_zero.periodic == _method("periodic", "k2")
    assert at_zero.threshold == _method("threshold", "tracking_error=0.01")
    assert at_zero.calibrated == _method("periodic", "k2")
    assert at_zero.always == _method("always")
    at_one = aggregation.calibrate(data, 0.01)
    assert at_one.periodic == _method("periodic", "k3")
    assert at_one.calibrated == _method("threshold", "tracking_error=0.01")


def test_report_header_and_completeness(rendered: tuple[str, Path]) -> None:
    text, _ = rendered
    assert text.startswith("# Results: Table I reproduced\n")
    assert "Generated by `empc report`" in text and "do not edit by hand" in text
    assert f"Report generated on: {MACHINE}" in text
    completeness = _section(text, "Completeness")
    assert _row(completeness, "1") == "| 1 | 18 | 16 | 1 | 1 | **partial** |"
    assert _row(completeness, "2") == "| 2 | 1 | 1 | 0 | 0 | complete |"
    assert "**Partial results:**" in completeness
    assert "Seeds per learner cell (learner x rho_c): 0..2." in completeness
    # (600 s PPO + 300 s DDQN) x 3 rho_c = 45 worker-minutes per seed; baselines 10 x 60 s;
    # (5 x 45 + 10) / 2 workers = 117.5 min
    assert "Fewer than 5 seeds" in completeness
    assert "one seed of every learner cell takes 45 worker-minutes" in completeness
    assert "(10 worker-minutes) would need about 2.0 h of wall clock on 2 workers" in completeness
    assert "Not measured (no succeeded run): LSTDQ, SAC, DDQN+LSTM+PER, PPO+LSTM." in completeness


def test_complete_sweep_with_five_seeds_has_no_flag_or_sentence(tmp_path: Path) -> None:
    grid = Grid()
    for algorithm in TABLE_ONE_LEARNERS:
        for rho_c in TABLE_ONE_RHO_C:
            for seed in range(5):
                grid.run(algorithm, rho_c, seed=seed)
    runs, episodes = grid.write(tmp_path)
    text = command.render(runs, episodes, tmp_path / "results.md", MACHINE)
    completeness = _section(text, "Completeness")
    assert "complete |" in completeness and "partial" not in completeness.lower()
    assert "Seeds per learner cell (learner x rho_c): 5..5." in completeness
    assert "Fewer than" not in completeness


def test_table_one_x0_final_model(rendered: tuple[str, Path]) -> None:
    table = _section(rendered[0], "Table I under the authors' protocol")
    ppo = _row(table, "0", "PPO (final)")
    # x0 costs 0.1 and 0.3 over 2 seeds; one left the band; A_f 0.9 and 0.7; the paper's PPO row
    assert ppo == (
        "| 0 | PPO (final) | 2 | 0.200 ± 0.141 | 0.200 [0.150, 0.250] | 1/0/1 of 2 | 0.800 | "
        "0.200 | 0.055 | 0.990 | 0.058 | sample |"
    )
    assert _row(table, "0", "DDQN (final)").startswith("| 0 | DDQN (final) | 1 | 0.200 | ")
    assert _row(table, "0", "always (k1)").startswith("| 0 | always (k1) | 1 | 0.050 |")
    # chosen on validation: k2 and tracking_error=0.01, although k3 and state_deviation are
    # cheaper on x0
    assert _row(table, "0", "periodic [k2]").startswith("| 0 | periodic [k2] | 1 | 0.070 |")
    threshold = _row(table, "0", "threshold [tracking_error=0.01]")
    assert "| 1.606 | 0.118 | 1.606 |" in threshold
    assert "periodic [k3]" not in table.split("| 0.01 |")[0]
    assert "state_deviation" not in table
    assert "(selected)" not in table


def test_robust_tables_pool_seeds_and_test_starts(rendered: tuple[str, Path]) -> None:
    robust = _section(rendered[0], "Robust protocol")
    ppo = np.array(_offset(0.08) + _offset(0.094))
    seed_means = [np.mean(_offset(0.08)), np.mean(_offset(0.094))]
    expected = f"{ppo.mean():.3f} ± {np.std(seed_means, ddof=1):.3f}"
    assert _row(robust, "0", "PPO (final)").startswith(
        f"| 0 | PPO (final) | 2 | 0.120 | {expected} | "
    )
    assert "| 95/2/3 of 100 |" in _row(robust, "0", "PPO (final)")
    assert "| 40/5/5 of 50 |" in _row(robust, "0", "DDQN (final)")
    assert _row(robust, "0", "PPO (selected)").startswith("| 0 | PPO (selected) | 2 | — | 0.220 ")
    # the always run's older attempt (cost 9) and the failed PPO run (cost 0) are left out
    # one run (a deterministic baseline): its mean, no ± (the spread over starts is the IQR)
    assert _row(robust, "0", "always (k1)").startswith("| 0 | always (k1) | 1 | 0.120 | 0.120 | ")
    assert "±" not in _row(robust, "0", "always (k1)")
    calibration = _section(rendered[0], "Robust protocol").split("### Calibration")[1]
    assert _row(calibration, "0", "periodic [k2]") == (
        "| 0 | periodic [k2] | 0.100 | 0.080 | **calibrated baseline** |"
    )
    assert _row(calibration, "0", "periodic [k3]") == "| 0 | periodic [k3] | 0.200 | 0.050 |  |"
    assert _row(calibration, "0", "threshold [tracking_error=0.01]").endswith(
        "| 0.150 | 0.320 | best of its kind |"
    )
    assert _row(calibration, "0.01", "threshold [tracking_error=0.01]").endswith(
        "| **calibrated baseline** |"
    )


def test_paired_differences_and_claims(rendered: tuple[str, Path]) -> None:
    paired = _section(rendered[0], "Paired differences")
    # PPO final seeds 0.08 + h, 0.094 + h against always 0.10 + h: resampled seed means give
    # -0.02, -0.013 or -0.006
    assert _row(paired, "0", "PPO (final)", "always (k1)") == (
        "| 0 | PPO (final) | always (k1) | 2 | 50 | -0.0130 | [-0.0200, -0.0060] |"
    )
    assert _row(paired, "0", "PPO (final)", "periodic [k2]") == (
        "| 0 | PPO (final) | periodic [k2] | 2 | 50 | +0.0270 | [+0.0200, +0.0340] |"
    )
    assert _row(paired, "0.01", "PPO (selected)", "threshold [tracking_error=0.01]").endswith(
        "| -0.0900 | [-0.1000, -0.0800] |"
    )
    claims = paired.split("### Claims")[1]
    assert (
        "- PPO (final) is cheaper than always (k1) at rho_c=0 (mean paired difference -0.0130"
        in claims
    )
    assert "- PPO (final) costs more than periodic [k2] at rho_c=0 (" in claims
    assert (
        "- PPO (selected) is cheaper than threshold [tracking_error=0.01] at rho_c=0.01 (" in claims
    )
    assert "- DDQN (final) vs periodic [k2] at rho_c=0: no difference shown (interval [" in claims
    # 2 rho_c x 2 learners x 2 models x 2 references
    assert claims.count("\n- ") == 16


def test_in_short_answers_per_rho(rendered: tuple[str, Path]) -> None:
    short = _section(rendered[0], "In short")
    line_zero = next(line for line in short.splitlines() if line.startswith("- **rho_c = 0**"))
    assert "lowest test cost periodic [k2] (0.080)" in line_zero
    assert "best learner DDQN (final) (0.090)" in line_zero
    assert "no learner beats the calibrated baseline periodic [k2] (95% intervals)" in line_zero
    assert "; the best learner ties it (mean paired difference +0.0100, Holm-adjusted " in line_zero
    line_one = next(line for line in short.splitlines() if line.startswith("- **rho_c = 0.01**"))
    assert "lowest test cost PPO (selected) (0.330)" in line_one
    assert (
        "against the calibrated baseline threshold [tracking_error=0.01], at 95% per comparison: "
        "PPO (selected) beats it; with the Holm adjustment: PPO (selected) beats it (mean paired "
        "difference -0.0900, Holm-adjusted 97.5% interval [-0.1000, -0.0800])." in line_one
    )
    # two claims (one per line), Holm at 0.05 / 2 for the smaller p-value, then 0.05
    assert "one family of 2 claims" in short
    assert "Holm-adjusted 95% interval" in line_zero


def test_figure_timing_other_runs_and_regenerate(rendered: tuple[str, Path]) -> None:
    text, output = rendered
    figure = output.parent / "results" / "tradeoff.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 10_000
    assert "![A_f vs E_mpc](results/tradeoff.png)" in text
    timing = _section(text, "Timing")
    # PPO 4 x 600 s, DDQN 2 x 300 s, 10 baselines x 60 s; the failed run's 999 s left out
    assert _row(timing, "1") == (
        "| 1 | Table I grid | 60.0 | 120.0 | 30.0 | "
        "always 2.0, ddqn 10.0, periodic 4.0, ppo 40.0, threshold 4.0 |"
    )
    assert _row(timing, "2").startswith("| 2 | extended grid | 2.0 | 60.0 | 1.0 |")
    other = _section(text, "Runs outside the Table I and robust grids")
    assert _row(other, "ddqn[k-obs,rand20]") == "| ddqn[k-obs,rand20] | 0.01 | 1 | 1.000 |"
    regenerate = _section(text, "How to regenerate")
    assert ".venv/bin/empc reproduce --grid table1 --seeds 5 --workers 2" in regenerate
    assert ".venv/bin/empc serve --port 8000 --workers 0 &" in regenerate
    assert ".venv/bin/empc report --api http://127.0.0.1:8000 --sweep 1 --sweep 2" in regenerate
    assert "superseded" in _section(text, "Protocol")


def test_empty_export_says_no_runs(tmp_path: Path) -> None:
    runs, episodes = Grid().write(tmp_path)
    text = command.render(runs, episodes, tmp_path / "results.md", MACHINE)
    for title in (
        "Completeness",
        "In short",
        "Table I under the authors' protocol",
        "Robust protocol",
        "Paired differences",
        "Trade-off",
        "Timing",
        "Runs outside the Table I and robust grids",
    ):
        assert "No runs." in _section(text, title), title
    assert not (tmp_path / "results" / "tradeoff.png").exists()


# --- the robust grid -----------------------------------------------------------------------

# Every planned run of both grids by name: the configs run_configs.json holds for learner runs.
PLANNED = {p.name: p for p in (*table_one_runs("paper", 5), *robust_runs("paper", 5))}
SAFE = {
    p.config.algorithm: method_label(p.config.algorithm, p.config.model_dump(mode="json"))
    for p in robust_runs("paper", 1)
    if SAFE_ARM_TAG in p.tags
}
GUARDED = "tracking_error_or_steps=0.01,k4"
GUARD_ALONE = "tracking_error_or_steps=0.01,k5"
# (algorithm, setting, validation cost, test offset) of the baselines at each robust rho_c: the
# test starts would pick periodic k2 and the looser guarded rule, validation picks k3 and
# GUARDED; plain tracking_error=0.01 has the lowest validation cost of all thresholds but is not
# a guarded rule.
ROBUST_BASELINES = (
    ("always", "", 1.0, 1.0),
    ("periodic", "k1", 1.0, 1.0),
    ("periodic", "k2", 0.6, 0.45),
    ("periodic", "k3", 0.5, 0.5),
    ("threshold", "tracking_error=0.01", 0.3, 0.9),
    ("threshold", GUARDED, 0.4, 0.4),
    ("threshold", "tracking_error_or_steps=0.04,k5", 0.45, 0.3),
    # the guard alone (ROBUST_GUARD's settings): PPO safe's selected test costs at rho_c 0.01
    ("threshold", GUARD_ALONE, 0.5, 0.35),
)


def _learner_run(
    grid: Grid,
    algorithm: str,
    arm: str,
    rho_c: float,
    seed: int,
    *,
    validation: float,
    test: float,
    final_validation: float,
    final_test: float,
    outcomes: list[str] | None = None,
    status: str = "succeeded",
) -> int:
    """A learner run; ``validation``/``test``: its selected model's costs (offsets + h)."""
    method = SAFE[algorithm] if arm == "safe" else _method(algorithm)
    sweep, tags = (2, "robust;learner;safe-arm") if arm == "safe" else (1, "table-i;learner")
    run_id = grid.run(
        algorithm,
        rho_c,
        seed=seed,
        validation=final_validation,  # the validation_cost column: the final model's
        method=method,
        sweep=sweep,
        tags=tags,
        status=status,
        wall_time_s=600.0,
        summary={"best_cost": test},
    )
    grid.episodes_of(run_id, "x0", [final_test])
    grid.episodes_of(run_id, "validation", [final_validation] * GRID_VALIDATION_STARTS)
    grid.episodes_of(run_id, "validation", [validation] * GRID_VALIDATION_STARTS, model="best")
    grid.episodes_of(run_id, "test", _offset(final_test))
    grid.episodes_of(run_id, "test", _offset(test), model="best", outcomes=outcomes)
    name = grid.runs[-1]["name"]
    grid.configs[str(run_id)] = {
        "name": name,
        "sweep_id": sweep,
        "config": PLANNED[name].config.model_dump(mode="json"),
        "guard_solves": {"final": 3.0, "best": 2.5} if arm == "safe" else {"final": 0.0},
    }
    return run_id


def _robust_grid(safe_status: str = "succeeded") -> Grid:
    """Sweep 1 (Table I): baselines and the paper arm; sweep 2 (robust): the same baselines
    again (their costs shifted by +1, so a table that counts the copies shows it) and the safe
    arm.

    rho_c = 0.01: PPO safe (5 seeds; selected validation 0.30, test 0.35 + h, 2 off_path
    episodes) is the best by validation; DDQN safe would be by test cost (0.20 + h) and by the
    validation_cost column (its final model: 0.10). Against always 1.0 + h, k3 0.5 + h and
    GUARDED 0.4 + h: -0.65, -0.15, -0.05, all met.
    rho_c = 0.001: PPO safe with 3 seeds (validation 0.2, test 0.45 + h, 2 left_band): +0.05
    against GUARDED (not met), provisional.
    """
    grid = Grid()
    for sweep, shift, tags in ((1, 0.0, "table-i;baseline"), (2, 1.0, "robust;baseline")):
        for rho_c in (0.001, 0.01):
            for algorithm, setting, validation, test in ROBUST_BASELINES:
                grid.baseline(
                    algorithm,
                    rho_c,
                    validation + shift,
                    test + shift,
                    1.0,
                    setting=setting,
                    sweep=sweep,
                    tags=tags,
                )
    off_path = ["off_path"] * 2 + ["ok"] * (GRID_TEST_STARTS - 2)
    left_band = ["left_band"] * 2 + ["ok"] * (GRID_TEST_STARTS - 2)
    for seed in range(2):
        for rho_c, validation, test in ((0.01, 0.35, 0.45), (0.001, 0.5, 0.5)):
            _learner_run(
                grid,
                "ppo",
                "paper",
                rho_c,
                seed,
                validation=validation,
                test=test,
                final_validation=0.5,
                final_test=0.5,
            )
    for seed in range(5):
        _learner_run(
            grid,
            "ppo",
            "safe",
            0.01,
            seed,
            validation=0.30,
            test=0.35,
            final_validation=0.32,
            final_test=0.36,
            outcomes=off_path if seed == 0 else None,
            status=safe_status,
        )
        _learner_run(
            grid,
            "ddqn",
            "safe",
            0.01,
            seed,
            validation=0.38,
            test=0.20,
            final_validation=0.10,
            final_test=0.9,
            status=safe_status,
        )
    for seed in range(3):
        _learner_run(
            grid,
            "ppo",
            "safe",
            0.001,
            seed,
            validation=0.2,
            test=0.45,
            final_validation=0.25,
            final_test=0.5,
            outcomes=left_band if seed == 1 else None,
            status=safe_status,
        )
    return grid


@pytest.fixture()
def robust_rendered(tmp_path: Path) -> tuple[str, Path]:
    runs, episodes = _robust_grid().write(tmp_path / "csv")
    output = tmp_path / "docs" / "results.md"
    return command.render(runs, episodes, output, MACHINE), output


def _rho_block(text: str, rho_c: str) -> str:
    section = _section(text, "Robust grid: safe arm vs paper arm")
    start = section.index(f"### rho_c = {rho_c}\n")
    end = section.find("\n### ", start + 1)
    return section[start : end if end >= 0 else len(section)]


def _goal(block: str, start: str) -> str:
    lines = [line for line in block.splitlines() if line.startswith(f"- {start}")]
    assert len(lines) == 1, f"{start!r}: {len(lines)} lines in\n{block}"
    return lines[0]


def test_deduplicate_keeps_the_lowest_sweep_then_run_id() -> None:
    runs = pd.DataFrame(
        {
            "id": [1.0, 2.0, 3.0, 4.0, 5.0],
            "name": ["always", "always", "always", "ppo", ""],
            "status": ["succeeded", "succeeded", "failed", "succeeded", "succeeded"],
            "sweep_id": [2.0, 1.0, 0.0, math.nan, math.nan],
            "tags": [""] * 5,
        }
    )
    kept = aggregation.deduplicate(runs)
    # the failed copy (sweep 0) is never kept; sweep 1 beats sweep 2; nameless runs all stay
    assert kept["id"].tolist() == [2.0, 4.0, 5.0]
    assert kept["replicate"].tolist() == [0, 0, 0]


def test_a_rerun_sweep_adds_replicates_another_grids_copy_does_not() -> None:
    # sweep 1: the Table I grid; sweep 2: the robust grid (plans the same baseline name);
    # sweep 3: the Table I grid again (--rerun)
    runs = pd.DataFrame(
        {
            "id": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
            "name": ["always", "always", "always", "ppo s0", "ppo s0", "ppo s1", "ppo s1"],
            "status": ["succeeded"] * 5 + ["failed", "succeeded"],
            "sweep_id": [1.0, 2.0, 3.0, 1.0, 3.0, 1.0, 3.0],
            "tags": ["table-i", "robust", "table-i", "table-i", "table-i", "table-i", "table-i"],
            "seed": [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0],
        }
    )
    assert methods.rerun_sweeps(runs) == {3}
    kept = aggregation.deduplicate(runs).sort_values("id")
    # the robust grid's copy of always is a duplicate; sweep 3's runs are replicates, and
    # sweep 3's ppo s1 is the first succeeded run of its name
    assert kept["id"].tolist() == [1.0, 3.0, 4.0, 5.0, 7.0]
    assert kept["replicate"].tolist() == [0, 1, 0, 1, 0]
    ppo = kept[kept["name"].str.startswith("ppo")]
    assert aggregation.replicate_text(ppo) == "2 x 1..2"
    assert aggregation.replicate_text(ppo[ppo["seed"] == 0]) == "1 x 2"
    assert aggregation.replicate_text(kept[kept["id"].isin([4.0, 7.0])]) == "2"


def test_robust_section_lists_every_learner_and_arm_beside_the_baselines(
    robust_rendered: tuple[str, Path],
) -> None:
    text, _ = robust_rendered
    block = _rho_block(text, "0.01")
    safe = _row(block, "PPO", "safe", "selected")
    h_mean = float(np.mean(H))
    pooled = stats.summarize(_offset(0.35) * 5)
    assert safe == (
        f"| PPO | safe | selected | 5 | 0.300 | {0.35 + h_mean:.3f} ± 0.000 | "
        f"{pooled.median:.3f} [{pooled.q25:.3f}, {pooled.q75:.3f}] | 248/2/0 of 250 | 0.500 | "
        f"{0.35 + h_mean:.3f} | 2.50 | **best (validation)** |"
    )
    assert _row(block, "PPO", "safe", "final").startswith("| PPO | safe | final | 5 | 0.320 | ")
    assert _row(block, "PPO", "safe", "final").endswith("| 3.00 |  |")
    assert _row(block, "PPO", "paper", "selected").startswith(
        "| PPO | paper | selected | 2 | 0.350 | "
    )
    assert _row(block, "DDQN", "safe", "selected").startswith(
        "| DDQN | safe | selected | 5 | 0.380 | "
    )
    # baselines: chosen on validation (k3, GUARDED), one run each (the sweep-2 copies dropped)
    assert _row(block, "always (k1)", "baseline").startswith(
        f"| always (k1) | baseline | final | 1 | 1.000 | {1 + h_mean:.3f} | "
    )
    assert "| 50/0/0 of 50 |" in _row(block, "always (k1)", "baseline")
    assert _row(block, "periodic [k3]", "baseline").endswith("| best fixed period |")
    assert _row(block, f"threshold [{GUARDED}]", "baseline").endswith(
        "| best guarded threshold (tracking_error_or_steps) |"
    )
    # the lowest validation cost of every rule: the best rule over every family
    assert _row(block, "threshold [tracking_error=0.01]", "baseline").endswith(
        "| best threshold (tracking_error); **best rule over every family** |"
    )
    assert _row(block, f"threshold [{GUARD_ALONE}]", "baseline").endswith("| guard alone |")
    assert "periodic [k2]" not in block
    assert "DDQN | paper" not in block  # no paper-arm DDQN runs at this rho_c
    section = _section(text, "Robust grid: safe arm vs paper arm")
    assert "the one of the lowest sweep id (then the lowest run id)" in section
    assert "PPO | safe" not in _section(text, "Robust protocol")  # Table I sections: paper arm


def test_best_configuration_is_chosen_on_validation_starts(
    robust_rendered: tuple[str, Path],
) -> None:
    block = _rho_block(robust_rendered[0], "0.01")
    # DDQN safe: the lowest selected test cost (0.20 + h) and the lowest validation_cost
    # column (its final model, 0.10); PPO safe: the lowest selected validation cost (0.30)
    assert "**Best learned configuration**" in block
    assert f"**PPO, safe arm** (`{SAFE['ppo']}`), validation cost 0.3000 over 5 of 5 seeds" in block
    assert "| DDQN | safe | selected |" in block
    assert "best (validation)" not in _row(block, "DDQN", "safe", "selected")
    assert "Goal lines for PPO, safe arm at rho_c = 0.01:" in block


def test_goal_verdicts_met_and_not_met_with_provisional_marking(
    robust_rendered: tuple[str, Path],
) -> None:
    text, _ = robust_rendered
    one = _rho_block(text, "0.01")
    assert _goal(one, "no test episode leaves the band") == (
        "- no test episode leaves the band: met (0 of 250 test episodes left the band, "
        "2 off_path (5 runs x test starts))"
    )
    # the best rule over every family by validation cost: tracking_error=0.01 (0.30), though
    # its test cost (0.90 + h) is the highest of the thresholds
    assert _goal(one, "beats the best calibrated rule over every family") == (
        "- beats the best calibrated rule over every family (threshold [tracking_error=0.01], "
        "the threshold (tracking_error) rule): met (beats: mean paired difference -0.5500, 95% "
        "interval [-0.5500, -0.5500], 5 runs x 50 test starts)"
    )
    tradeoff = _goal(one, "the learned configuration's (A_f, E_mpc) points")
    assert "every rho_c >= 0.001: not measured: no runs tagged 'tradeoff'" in tradeoff
    assert "provisional" not in one

    thousandth = _rho_block(text, "0.001")
    mark = " — provisional (3 of 5 seeds)"
    assert _goal(thousandth, "no test episode leaves the band") == (
        "- no test episode leaves the band: not met: by 2 episodes (2 of 150 test episodes "
        f"left the band, 0 off_path (3 runs x test starts)){mark}"
    )
    best = _goal(thousandth, "beats the best calibrated rule over every family")
    assert ": met (beats: mean paired difference -0.4500" in best and best.endswith(mark)
    assert not _goal(thousandth, "the learned configuration's").endswith(mark)  # not measured


def test_each_verdict_word_from_the_paired_interval(robust_rendered: tuple[str, Path]) -> None:
    text, _ = robust_rendered
    one, thousandth = _rho_block(text, "0.01"), _rho_block(text, "0.001")
    # beats: upper end below 0 (PPO safe 0.35 + h against k3's 0.50 + h)
    assert _goal(one, "beats periodic [k3]") == (
        "- beats periodic [k3] (the fixed period rule): mean paired difference -0.1500, 95% "
        "interval [-0.1500, -0.1500], 5 runs x 50 test starts"
    )
    # loses: lower end above 0 (PPO safe 0.45 + h against GUARDED's 0.40 + h at rho_c 0.001)
    assert _goal(thousandth, f"loses to threshold [{GUARDED}]").startswith(
        f"- loses to threshold [{GUARDED}] (the guarded threshold (tracking_error_or_steps) "
        "rule): mean paired difference +0.0500, 95% interval [+0.0500, +0.0500]"
    )
    # ties: the interval contains 0 (PPO safe selected's test costs are the guard alone's)
    contribution = _section(text, "Robust grid: safe arm vs paper arm")
    contribution = contribution[
        contribution.index("Learned contribution of each guarded learner at rho_c = 0.01") :
    ]
    assert f"against the guard alone (threshold [{GUARD_ALONE}])" in contribution
    assert _row(contribution, "PPO", "selected") == "| PPO | selected | 5 | ties | 0 | [0, 0] |"
    assert _row(contribution, "PPO", "final").startswith("| PPO | final | 5 | loses | +0.0100 |")
    assert _row(contribution, "DDQN", "selected").startswith("| DDQN | selected | 5 | beats |")
    # only the safe arm has a guard: PPO and DDQN safe x (selected, final); no paper-arm row
    table = contribution.split("\n\n")[1].splitlines()
    assert len(table) == 2 + 4, table


def test_a_rule_chosen_for_two_families_is_one_comparison(tmp_path: Path) -> None:
    runs, episodes = _robust_grid().write(tmp_path / "csv")
    data = aggregation.prepare(loading.load_runs(runs), loading.load_episodes(episodes))
    calibration = aggregation.calibrate(data, 0.01)
    k1 = next(m for m, g in data.methods.items() if g.same_as_always)
    # as at rho_c 0.001 of the export: the best fixed period is k1, which is always-triggering
    rules = tuple(
        (family, k1 if family == aggregation.FAMILY_PERIOD else rule)
        for family, rule in calibration.rules
    )
    calibration = replace(calibration, rules=rules)
    families = verdicts.rule_families(data, calibration)
    assert calibration.always is not None
    assert families[calibration.always] == ["always", "fixed period"] and k1 not in families
    found = verdicts.rule_comparisons(data, calibration, SAFE["ppo"], "best")
    assert [c.name for c in found].count("always (k1)") == 1 and len(found) == len(families)
    always = next(c for c in found if c.name == "always (k1)")
    assert always.roles == "the always and fixed period rule"
    assert always.difference.mean == pytest.approx(-0.65)


def test_rule_verdict_misses_by_the_upper_end_of_the_interval() -> None:
    d = stats.PairedDifference(-0.01, -0.03, 0.02, 5, 50)
    comparison = verdicts.RuleComparison(
        "threshold[x]",
        "threshold [x]",
        ("threshold (x)",),
        True,
        d,
        (np.zeros((1, 1)), np.zeros(1)),
    )
    verdict = verdicts.rule_verdict(comparison)
    assert verdict.met is False
    assert verdict.line() == (
        "- beats the best calibrated rule over every family (threshold [x], the threshold (x) "
        "rule): not met: by the interval's upper end +0.0200 (ties: mean paired difference "
        "-0.0100, 95% interval [-0.0300, +0.0200], 5 runs x 50 test starts)"
    )
    assert (
        verdicts.rule_verdict(None)
        .line()
        .startswith("- beats the best calibrated rule over every family: not measured: ")
    )


def test_tradeoff_verdict_against_the_periodic_front(tmp_path: Path) -> None:
    def data(points: list[tuple[float, float, float]]) -> aggregation.ReportData:
        grid = Grid()
        for period, a_f, e_mpc in ((1, 1.0, 0.05), (2, 0.5, 0.1), (4, 0.25, 0.3)):
            grid.run("periodic", 0.01, setting=f"k{period}", summary={"A_f": a_f, "E_mpc": e_mpc})
        grid.run("always", 0.1, tags="tradeoff;baseline")  # the sweep's baselines carry its tag
        for seed, (rho_c, a_f, e_mpc) in enumerate(points):
            grid.run(
                "ppo",
                rho_c,
                seed=seed,
                method=SAFE["ppo"],
                tags="tradeoff;learner",
                summary={"best_A_f": a_f, "best_E_mpc": e_mpc},
            )
        runs, episodes = grid.write(tmp_path / str(len(points)))
        return aggregation.prepare(loading.load_runs(runs), loading.load_episodes(episodes))

    curve = methods.TRADEOFF_CURVE_RHO_C
    assert curve[0] == 0.001 and len(curve) == 5  # the robust grid's 2 + the trade-off grid's 3
    # Every point at A_f 0.5 lies 0.01 below the front; rho_c=0.0001 is outside the curve.
    below = verdicts.tradeoff_verdict(
        data([(r, 0.5, 0.09) for r in curve] + [(0.0001, 0.25, 9.0)]), SAFE["ppo"]
    )
    assert below.met is True and "rho_c=0.001: A_f 0.500, E_mpc 0.0900 (-0.0100" in below.detail
    assert "rho_c=0.0001" not in below.detail
    # one seed per point: said per point, and the line is provisional until every point has 5
    assert "from the front, 1 seed)" in below.detail
    assert below.provisional.startswith(" — provisional (seeds rho_c=0.001: 1 of 5")
    assert below.line().endswith(below.provisional)
    # at A_f 0.375 the front is (0.1 + 0.3) / 2 = 0.2: 0.25 is 0.05 above it
    above = verdicts.tradeoff_verdict(
        data([(r, 0.5, 0.09) for r in curve if r != 0.01] + [(0.01, 0.375, 0.25)]), SAFE["ppo"]
    )
    assert above.met is False and above.by == "+0.0500 E_mpc above the front at rho_c=0.01"
    # a point missing: not measured, naming it
    partial = verdicts.tradeoff_verdict(data([(r, 0.5, 0.09) for r in curve[:-1]]), SAFE["ppo"])
    assert partial.met is None and f"lacks rho_c {curve[-1]:g}" in partial.detail
    assert verdicts.tradeoff_verdict(data([]), SAFE["ppo"]).met is None
    # another configuration (the sweep was run for ppo's): not measured, naming the swept one
    elsewhere = verdicts.tradeoff_verdict(data([(r, 0.5, 0.09) for r in curve]), SAFE["ddqn"])
    assert elsewhere.met is None
    assert "has no trade-off sweep of its own" in elsewhere.detail
    assert f"the sweep was run for `{SAFE['ppo']}`; that configuration's" in elsewhere.detail


def test_baselines_of_two_sweeps_are_counted_once(robust_rendered: tuple[str, Path]) -> None:
    text, _ = robust_rendered
    completeness = _section(text, "Completeness")
    # 8 baselines x 2 rho_c planned by both sweeps
    assert "Left out as duplicates: 16 succeeded runs." in completeness
    # each sweep's own runs, copies included: 16 baselines + 4 paper-arm / 13 safe-arm runs
    assert _row(completeness, "1") == "| 1 | 20 | 20 | 0 | 0 | complete |"
    assert _row(completeness, "2") == "| 2 | 29 | 29 | 0 | 0 | complete |"
    table = _section(text, "Table I under the authors' protocol")
    # sweep 1's always (x0 1.0); sweep 2's copy has validation 2.0, test 2.0 + h
    assert _row(table, "0.01", "always (k1)").startswith("| 0.01 | always (k1) | 1 | 1.000 |")
    calibration = _section(text, "Robust protocol").split("### Calibration")[1]
    assert _row(calibration, "0.01", "periodic [k3]") == (
        "| 0.01 | periodic [k3] | 0.500 | 0.520 | best of its kind |"
    )
    timing = _section(text, "Timing")
    # the robust sweep: 16 baselines x 60 s + 13 safe-arm learners x 600 s = 146 worker-minutes
    assert _row(timing, "2").startswith("| 2 | robust grid | 146.0 | 60.0 | 73.0 | ")
    assert _row(timing, "1").startswith("| 1 | Table I grid | 56.0 | 60.0 | 28.0 | ")


def test_best_trigger_json_validates_and_runs_with_a_seed(
    robust_rendered: tuple[str, Path],
) -> None:
    text, output = robust_rendered
    results = output.parent / "results"
    path = results / "best_trigger_rho_0.01.json"
    config = RunConfig.model_validate(json.loads(path.read_text()))
    assert config == PLANNED[f"{SAFE['ppo']} rho_c=0.01 seed=0"].config
    assert config.guard == ROBUST_GUARD and config.observation.kind == "features"
    thousandth = RunConfig.model_validate_json(
        (results / "best_trigger_rho_0.001.json").read_text()
    )
    assert (thousandth.algorithm, thousandth.rho_c, thousandth.seed) == ("ppo", 0.001, 0)
    assert "[`results/best_trigger_rho_0.01.json`](results/best_trigger_rho_0.01.json)" in text
    # ``empc run --config <file> --seed N --json`` takes it, the seed replaced
    parser = argparse.ArgumentParser()
    run_command.add_arguments(parser)
    args = parser.parse_args(["--config", str(path), "--seed", "3", "--json"])
    assert run_command.build_config(args) == config.model_copy(update={"seed": 3})


def test_best_trigger_config_must_be_that_runs(tmp_path: Path) -> None:
    grid = _robust_grid()
    chosen = next(k for k, v in grid.configs.items() if v["name"].startswith(SAFE["ppo"]))
    grid.configs[chosen]["name"] = "another run"
    runs, episodes = grid.write(tmp_path / "csv")
    output = tmp_path / "docs" / "results.md"
    text = command.render(runs, episodes, output, MACHINE)
    assert not (output.parent / "results" / "best_trigger_rho_0.01.json").exists()
    assert f"the config of run {chosen} in run_configs.json is another run's" in text


@pytest.mark.parametrize("status", ["succeeded", "queued"])
def test_no_robust_section_or_best_trigger_without_safe_arm_runs(
    tmp_path: Path, status: str
) -> None:
    # the Table I grid alone, or the robust grid before any safe-arm run succeeded
    grid = _grid() if status == "succeeded" else _robust_grid(safe_status=status)
    runs, episodes = grid.write(tmp_path / "csv")
    output = tmp_path / "docs" / "results.md"
    text = command.render(runs, episodes, output, MACHINE)
    assert "## Robust grid" not in text and "Goal lines" not in text
    assert list((output.parent / "results").glob("best_trigger_*")) == []
    assert (output.parent / "results" / "tradeoff.png").exists()  # the rest is rendered


def test_period_k1_is_shown_once_as_always(tmp_path: Path) -> None:
    grid = Grid()
    grid.baseline("always", 0.0, 0.10, 0.10, 0.05)
    grid.baseline("periodic", 0.0, 0.10, 0.10, 0.05, setting="k1")  # the best period
    grid.baseline("periodic", 0.0, 0.20, 0.05, 0.04, setting="k2")
    grid.baseline("threshold", 0.0, 0.30, 0.30, 0.3, setting="tracking_error=0.01")
    grid.learner(
        "ppo",
        0.0,
        0,
        _offset(0.08),
        _offset(0.09),
        x0=0.1,
        validation=0.1,
        wall_time_s=60.0,
        action_selection="sample",
    )
    runs, episodes = grid.write(tmp_path)
    text = command.render(runs, episodes, tmp_path / "results.md", MACHINE)
    for title in ("Table I under the authors' protocol", "Paired differences"):
        assert "periodic [k1]" not in _section(text, title), title
    assert "| 0 | always (k1) | 1 |" in _section(text, "Table I under the authors' protocol")
    calibration = _section(text, "Robust protocol").split("### Calibration")[1]
    assert _row(calibration, "0", "periodic [k1] (= always)").endswith(
        "| **calibrated baseline** |"
    )
    claims = _section(text, "Paired differences").split("### Claims")[1]
    assert claims.count("\n- ") == 2  # final and selected, against always only
    short = _section(text, "In short")
    assert "the calibrated baseline always (k1)" in short


# --- export and command ------------------------------------------------------------------------


def _csv_text(rows: list[dict[str, Any]], columns: tuple[str, ...]) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buffer.getvalue()


def _server(grid: Grid, seen: list[httpx.URL]) -> httpx.MockTransport:
    def handler(request: httpx.Request) -> httpx.Response:
        seen.append(request.url)
        if request.url.path.startswith("/api/runs/"):
            run_id = request.url.path.rsplit("/", 1)[1]
            entry = grid.configs.get(run_id, {"guard_solves": {}, "config": None})
            evaluation = {
                "models": {
                    m: {"test": {"guard_solves": v}} for m, v in entry["guard_solves"].items()
                },
                **grid.builds.get(run_id, {}),
            }
            row = grid.runs[int(run_id) - 1]
            body = {"id": int(run_id), "name": row["name"], "sweep_id": row["sweep_id"]}
            return httpx.Response(
                200, json={**body, "config": entry["config"], "evaluation": evaluation}
            )
        sweep = int(request.url.params["sweep_id"])
        if request.url.path == "/api/runs.csv":
            rows = [r for r in grid.runs if r["sweep_id"] == sweep]
            return httpx.Response(200, text=_csv_text(rows, RUN_COLUMNS))
        if request.url.path == "/api/evaluation_episodes.csv":
            ids = {r["id"] for r in grid.runs if r["sweep_id"] == sweep}
            rows = [e for e in grid.episodes if e["run_id"] in ids]
            return httpx.Response(200, text=_csv_text(rows, EPISODE_COLUMNS))
        return httpx.Response(404)

    return httpx.MockTransport(handler)


def test_export_concatenates_sweeps_and_renders_the_same(tmp_path: Path) -> None:
    grid = _grid()
    seen: list[httpx.URL] = []
    with httpx.Client(base_url="http://server", transport=_server(grid, seen)) as client:
        runs, episodes = loading.export_csvs(client, [1, 2], tmp_path / "results")
    assert (runs, episodes) == (
        tmp_path / "results" / "runs.csv",
        tmp_path / "results" / "evaluation_episodes.csv",
    )
    succeeded = [r["id"] for r in grid.runs if r["status"] == "succeeded"]
    assert [(u.path, dict(u.params)) for u in seen] == [
        ("/api/runs.csv", {"sweep_id": "1", "limit": "100000"}),
        ("/api/runs.csv", {"sweep_id": "2", "limit": "100000"}),
        ("/api/evaluation_episodes.csv", {"sweep_id": "1"}),
        ("/api/evaluation_episodes.csv", {"sweep_id": "2"}),
        *((f"/api/runs/{i}", {}) for i in sorted(succeeded)),  # each run's solver build
    ]
    exported = pd.read_csv(runs, dtype=str, keep_default_na=False)
    assert len(exported) == len(grid.runs) and list(exported.columns) == list(RUN_COLUMNS)
    assert exported.loc[exported["status"] == "queued", "finished_at"].tolist() == [""]
    assert len(pd.read_csv(episodes)) == len(grid.episodes)
    # no safe-arm run: no config is kept and the file is empty; no build recorded: none written
    assert json.loads((tmp_path / "results" / loading.SOLVER_BUILDS_JSON).read_text()) == {}
    assert json.loads((tmp_path / "results" / loading.RUN_CONFIGS_JSON).read_text()) == {}
    direct = _grid().write(tmp_path / "direct")
    output = tmp_path / "results.md"
    from_export = command.render(runs, episodes, output, MACHINE)
    from_direct = command.render(*direct, output, MACHINE)
    strip = [line for line in from_export.splitlines() if not line.startswith("Generated by")]
    assert strip == [line for line in from_direct.splitlines() if not line.startswith("Generated")]


def test_export_fetches_the_learner_configs_of_a_robust_report(tmp_path: Path) -> None:
    grid = _robust_grid()
    seen: list[httpx.URL] = []
    with httpx.Client(base_url="http://server", transport=_server(grid, seen)) as client:
        runs, episodes = loading.export_csvs(client, [1, 2], tmp_path / "results")
    # every learner run of both arms at rho_c 0.001 and 0.01, none of the baselines
    fetched = sorted(int(u.path.rsplit("/", 1)[1]) for u in seen if u.path.startswith("/api/runs/"))
    succeeded = sorted(r["id"] for r in grid.runs if r["status"] == "succeeded")
    assert fetched == succeeded and len(grid.configs) == 17  # once each: configs and builds
    exported = json.loads((tmp_path / "results" / loading.RUN_CONFIGS_JSON).read_text())
    assert exported == grid.configs
    from_export = command.render(runs, episodes, tmp_path / "results.md", MACHINE)
    direct = grid.write(tmp_path / "direct")
    from_direct = command.render(*direct, tmp_path / "results.md", MACHINE)
    skip = ("Generated by", "Report generated")
    strip = [line for line in from_export.splitlines() if not line.startswith(skip)]
    assert strip == [line for line in from_direct.splitlines() if not line.startswith(skip)]
    assert "Goal lines for PPO, safe arm at rho_c = 0.01:" in from_export
    # without run_configs.json (CSV files only) the best configuration is named, not written
    (tmp_path / "results" / "best_trigger_rho_0.01.json").unlink()
    (tmp_path / "results" / loading.RUN_CONFIGS_JSON).unlink()
    text = command.render(runs, episodes, tmp_path / "results.md", MACHINE)
    assert not (tmp_path / "results" / "best_trigger_rho_0.01.json").exists()
    assert "Its RunConfig is not written: run " in text and "(export with --api)" in text


def test_export_fails_on_a_server_error(tmp_path: Path) -> None:
    transport = httpx.MockTransport(lambda request: httpx.Response(500))
    with (
        httpx.Client(base_url="http://server", transport=transport) as client,
        pytest.raises(httpx.HTTPStatusError),
    ):
        loading.export_csvs(client, [1], tmp_path)


def test_command_renders_from_csv_dir(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _grid().write(tmp_path / "csv")
    output = tmp_path / "docs" / "results.md"
    argv = ["report", "--csv-dir", str(tmp_path / "csv"), "--output", str(output)]
    assert cli_main(argv) == 0
    assert f"wrote {output}" in capsys.readouterr().out
    text = output.read_text()
    assert "## Paired differences on the test starts" in text
    assert "Report generated on: " in text and " cores, " in text
    assert (tmp_path / "docs" / "results" / "tradeoff.png").exists()


def test_command_argument_errors(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli_main(["report"]) == 2
    assert cli_main(["report", "--api", "http://127.0.0.1:9"]) == 2
    assert "--sweep is required" in capsys.readouterr().err


def test_registered_subcommand_and_layering() -> None:
    assert SUBCOMMANDS["report"] == (
        "worker.report",
        "Render docs/results.md from a sweep's exported CSVs.",
    )
    args = build_parser(["report"]).parse_args(["report", "--csv-dir", "x", "--sweep", "3"])
    assert args.sweep == [3] and args.output == Path("docs/results.md")
    for package in ("backend", "db"):
        for path in (ROOT / package).rglob("*.py"):
            assert "worker.report" not in path.read_text(), path
    assert not (ROOT / "docs" / "generate_results.py").exists()


def test_in_short_gives_the_robust_grids_verdict_count(robust_rendered: tuple[str, Path]) -> None:
    text, _ = robust_rendered
    short = _section(text, "In short")
    lines = [line for line in short.splitlines() if line.startswith("- **Robust grid, rho_c =")]
    assert len(lines) == len(ROBUST_RHO_C)
    at_001 = next(line for line in lines if "rho_c = 0.01**" in line)
    assert "the configuration chosen on validation starts is PPO, safe arm" in at_001
    assert "it meets 2 of 2 measured goal lines" in at_001
    assert "not measured yet" in at_001  # the trade-off line: no trade-off sweep in the fixture
    assert "beats threshold [tracking_error=0.01], the best rule over every family (mean " in at_001
    assert (
        f"Learned contribution: it ties the guard alone, threshold [{GUARD_ALONE}] (mean paired "
        "difference 0, Holm-adjusted " in at_001
    )
    at_0001 = next(line for line in lines if "rho_c = 0.001**" in line)
    assert "it meets 1 of 2 measured goal lines, provisional: 3 of 5 seeds" in at_0001
    assert f"loses to threshold [{GUARDED}] (mean paired difference +0.0500" in at_0001


def test_tradeoff_figure_shows_both_arms_and_the_guarded_rule(tmp_path: Path) -> None:
    runs, episodes = _robust_grid().write(tmp_path / "csv")
    data = aggregation.prepare(loading.load_runs(runs), loading.load_episodes(episodes))
    points = figures._figure_points(data, 0.01)
    arms = {method.arm for method, _, _ in points if method.algorithm == "ppo"}
    assert arms == {"paper", "safe"}
    guarded = aggregation.calibrate(data, 0.01).guarded
    labels = [method.label for method, _, _ in points]
    assert guarded is not None and guarded in labels
    assert len(labels) == len(set(labels)), "a setting chosen twice is drawn once"
    assert figures.tradeoff_figure(data, [0.01], tmp_path / "figure.png")
    assert (tmp_path / "figure.png").stat().st_size > 0


def test_a_short_grid_export_is_read_with_the_short_budgets_methods() -> None:
    """The short budget's labels name its smaller start sets (``[v4t8]``); an export of a short
    grid alone is reported with them, anything else with the paper budget's."""

    def labels(budget: str) -> list[str]:
        return [
            method_label(p.config.algorithm, p.config.model_dump(mode="json"))
            for p in table_one_runs(budget, 1)
        ]

    short, paper = labels("short"), labels("paper")
    assert set(short).isdisjoint(paper)
    assert set(methods.methods_of(pd.DataFrame({"method": short}))) == set(
        methods.grid_methods("short")
    )
    mixed = pd.DataFrame({"method": [*short, paper[0]]})
    assert set(methods.methods_of(mixed)) == set(methods.grid_methods())
    assert set(methods.methods_of(pd.DataFrame({"method": ["ppo"]}))) == set(methods.grid_methods())


def _timing_of(grid: Grid, tmp_path: Path) -> str:
    runs, _ = grid.write(tmp_path / "csv")
    return "\n".join(timing.timing(loading.load_runs(runs)))


def _table_one_sweep(
    grid: Grid, sweep: int, seeds: int, learner_s: float, baseline_s: float
) -> None:
    for seed in range(seeds):
        grid.run("ppo", 0.01, seed=seed, sweep=sweep, wall_time_s=learner_s, tags="table-i;learner")
    grid.run("always", 0.01, sweep=sweep, wall_time_s=baseline_s, method="always")


def test_a_rerun_of_a_grid_is_compared_per_run_with_the_sweep_before(tmp_path: Path) -> None:
    grid = Grid()
    _table_one_sweep(grid, sweep=1, seeds=2, learner_s=600.0, baseline_s=60.0)
    _table_one_sweep(grid, sweep=2, seeds=3, learner_s=300.0, baseline_s=30.0)
    timing = _timing_of(grid, tmp_path)
    assert "Sweep 2 against sweep 1 (Table I grid)" in timing
    assert _row(timing, "ppo") == "| ppo | 2 | 10.00 | 3 | 5.00 | 2.00x |"
    assert _row(timing, "always") == "| always | 1 | 1.00 | 1 | 0.50 | 2.00x |"
    # sweep 2's 3 ppo runs and 1 always run at sweep 1's minutes per run: 3 x 10 + 1 = 31
    assert "per run: 31.0 worker-minutes (15.5 on 2 workers); sweep 2 took 15.5 (7.8)" in timing
    assert "2.00x faster" in timing
    assert timing.rstrip().endswith("Sweep 2: 7.8 minutes; wall clock measured 60.0: **met**."), (
        timing
    )


def test_a_rerun_adds_replicates_and_fills_the_cells_left_open(tmp_path: Path) -> None:
    grid = Grid()
    _table_one_sweep(grid, sweep=1, seeds=2, learner_s=600.0, baseline_s=60.0)
    grid.run("ppo", 0.01, seed=2, sweep=1, status="failed", tags="table-i;learner")
    _table_one_sweep(grid, sweep=2, seeds=3, learner_s=300.0, baseline_s=30.0)
    runs, episodes = grid.write(tmp_path / "csv")
    data = aggregation.prepare(loading.load_runs(runs), loading.load_episodes(episodes))
    counted = data.done.sort_values(["name", "sweep_id"])
    # sweep 2 runs the Table I grid again: each of its runs is a replicate of its name
    assert list(zip(counted["seed"], counted["sweep_id"], counted["replicate"], strict=True)) == [
        (0, 1, 0), (0, 2, 1),  # always
        (0, 1, 0), (0, 2, 1), (1, 1, 0), (1, 2, 1),  # ppo seeds 0 and 1
        (2, 2, 0),  # ppo seed 2: sweep 1's run failed
    ]  # fmt: skip
    text = "\n".join(sections._duplicate_sentence(data))
    assert "Left out as duplicates: 0 succeeded runs." in text
    assert "Replicates: 3 runs of sweep 2 are a second run of a name (2 learner runs, " in text
    assert "from a later sweep, because the sweep that first planned their names has no " in text
    assert text.rstrip().endswith("succeeded run of them: 1 from sweep 2.")
    cell = next(c for c in aggregation.learner_cells(data, 0.01) if c.algorithm == "ppo")
    assert cell.seeds == (0, 0, 1, 1, 2) and cell.seed_count == 3


def test_the_seed_estimate_uses_the_latest_table_one_sweep_of_each_learner(
    tmp_path: Path,
) -> None:
    grid = Grid()
    _table_one_sweep(grid, sweep=1, seeds=2, learner_s=600.0, baseline_s=60.0)
    grid.run("ddqn", 0.01, sweep=1, wall_time_s=120.0, tags="table-i;learner")
    _table_one_sweep(grid, sweep=2, seeds=1, learner_s=300.0, baseline_s=30.0)
    runs, episodes = grid.write(tmp_path / "csv")
    data = aggregation.prepare(loading.load_runs(runs), loading.load_episodes(episodes))
    minutes, unmeasured = sections._learner_minutes_per_seed(data)
    # ppo from sweep 2 (300 s), ddqn only in sweep 1 (120 s); x 3 rho_c values
    assert minutes == pytest.approx((300.0 + 120.0) * 3 / 60.0)
    assert "PPO" not in unmeasured and "DDQN" not in unmeasured


def test_the_table_one_timing_goal_says_by_how_much_it_is_missed(tmp_path: Path) -> None:
    grid = Grid()
    _table_one_sweep(grid, sweep=1, seeds=3, learner_s=3000.0, baseline_s=60.0)  # 151 worker-min
    timing = _timing_of(grid, tmp_path)
    assert "against sweep" not in timing  # one sweep of the grid: nothing to compare
    assert "Sweep 1: 75.5 minutes; wall clock measured 60.0: **not met, by 15.5 minutes**." in (
        timing
    )


@pytest.mark.parametrize(("seeds", "status"), [(2, "succeeded"), (3, "failed")])
def test_the_timing_goal_is_not_measured_on_another_seed_count_or_a_partial_sweep(
    tmp_path: Path, seeds: int, status: str
) -> None:
    grid = Grid()
    _table_one_sweep(grid, sweep=1, seeds=seeds, learner_s=60.0, baseline_s=60.0)
    grid.run("ddqn", 0.0, sweep=1, status=status, tags="table-i;learner")
    timing = _timing_of(grid, tmp_path)
    state = "complete" if status == "succeeded" else "partial"
    assert f"Sweep 1 ({seeds} seeds, {state}): not measured." in timing


# --- the headroom grid's section ---------------------------------------------------------------
# On top of ``_grid``: baselines at rho_c 0.001 (always 0.50 + h; threshold tracking_error=0.01,
# validation 0.30, test 0.30 + h: the best rule there). The oracle (tag oracle) costs 0.30 + h at
# 0.01 and 0.28 + h at 0.001; the nominal lookahead 0.38 + h at 0.01. Imitation (2 seeds,
# selected model) 0.33 + h and 0.35 + h at 0.01 (one episode of seed 1 leaves the band), 0.25 + h
# at 0.001 (below the oracle). At 0.01 the best rule is threshold tracking_error=0.01 (0.40 + h):
# headroom +0.10, imitation - rule -0.06, share 0.06 / 0.10 = 0.60 (the seeds' spread
# widens the intervals to +-0.01, +-0.10).

IMITATION_METHOD = "imitation[teacher-model=plant,features,norm,v20t50]"
ORACLE_METHOD = "lookahead[model=plant,base=tracking_error=0.0025,v20t50]"
NOMINAL_METHOD = "lookahead[model=nominal,base=tracking_error=0.0025,v20t50]"


def _headroom_grid(with_oracle: bool = True) -> Grid:
    grid = _grid()
    grid.baseline("always", 0.001, 0.52, 0.50, 0.5)
    grid.baseline("threshold", 0.001, 0.30, 0.30, 0.3, setting="tracking_error=0.01")
    bounds = [(NOMINAL_METHOD, "headroom;nominal-lookahead", 0.01, 0.38)]
    if with_oracle:
        bounds += [
            (ORACLE_METHOD, "headroom;oracle", 0.01, 0.30),
            (ORACLE_METHOD, "headroom;oracle", 0.001, 0.28),
        ]
    for method, tags, rho_c, test in bounds:
        run_id = grid.run("lookahead", rho_c, method=method, sweep=5, tags=tags, validation=test)
        grid.episodes_of(run_id, "x0", [test])
        grid.episodes_of(run_id, "validation", [test] * GRID_VALIDATION_STARTS)
        grid.episodes_of(run_id, "test", _offset(test), a_f=[0.2] * GRID_TEST_STARTS)
    left = ["left_band"] + ["ok"] * (GRID_TEST_STARTS - 1)
    for rho_c, seed, test, outcomes in [
        (0.01, 0, 0.33, None),
        (0.01, 1, 0.35, left),
        (0.001, 0, 0.25, None),
    ]:
        run_id = grid.run(
            "imitation",
            rho_c,
            seed=seed,
            method=IMITATION_METHOD,
            sweep=5,
            tags="headroom;learner;safe-arm;imitation",
            validation=0.9,
        )
        grid.episodes_of(run_id, "validation", [0.9] * GRID_VALIDATION_STARTS)
        grid.episodes_of(run_id, "validation", [test] * GRID_VALIDATION_STARTS, model="best")
        grid.episodes_of(run_id, "test", _offset(test + 0.5))
        grid.episodes_of(run_id, "test", _offset(test), model="best", outcomes=outcomes)
    return grid


@pytest.fixture()
def headroom_rendered(tmp_path: Path) -> str:
    runs, episodes = _headroom_grid().write(tmp_path / "csv")
    return command.render(runs, episodes, tmp_path / "docs" / "results.md", MACHINE)


def test_no_headroom_section_without_an_oracle(tmp_path: Path) -> None:
    runs, episodes = _headroom_grid(with_oracle=False).write(tmp_path / "csv")
    text = command.render(runs, episodes, tmp_path / "docs" / "results.md", MACHINE)
    assert "## Headroom" not in text
    assert "oracle (red cross" not in text


def test_headroom_is_the_best_rule_minus_the_oracle(headroom_rendered: str) -> None:
    section = _section(headroom_rendered, "Headroom")
    # the lookaheads stand beside the rule as bounds; the nominal one at 0.01 only
    assert (
        _row(
            section,
            "0.01",
            "threshold [tracking_error=0.01]",
            "0.420",
            "0.320",
            "0.400",
            "+0.1000 [+0.1000, +0.1000]",
        )
        in section
    )
    assert (
        _row(
            section,
            "0.001",
            "threshold [tracking_error=0.01]",
            "0.320",
            "0.300",
            "—",
            "+0.0200 [+0.0200, +0.0200]",
        )
        in section
    )
    # a lookahead is never the best calibrated rule, however cheap it is
    assert "lookahead" not in _section(headroom_rendered, "In short")
    # the figure draws the oracle and the best rule on each panel
    figure = _section(headroom_rendered, "Trade-off: A_f vs E_mpc")
    assert "the oracle (red cross, a bound) and the best calibrated rule" in figure


def test_share_of_headroom_captured_and_a_learner_below_the_oracle(headroom_rendered: str) -> None:
    section = _section(headroom_rendered, "Headroom")
    assert (
        _row(
            section,
            "0.01",
            "imitation (selected)",
            "2",
            "0.360",
            "-0.0600 [-0.0700, -0.0500]",
            "beats",
            "+0.0400 [+0.0300, +0.0500]",
            "0.60 [0.50, 0.70]",
            "1 of 100",
        )
        in section
    )
    # 0.001: rule - learner = 0.05 against a headroom of 0.02: it beats the oracle, flagged
    assert "2.50 [2.50, 2.50]" in section
    assert "- rho_c = 0.001, imitation (selected): **Flag: below the oracle**" in section
    assert "rho_c = 0.01, imitation (selected): **Flag" not in section


def test_goal_line_words_and_distances(headroom_rendered: str) -> None:
    goals = _section(headroom_rendered, "Headroom").split("### Goal lines (issue 29)")[1]
    assert (
        "beats the best calibrated rule threshold [tracking_error=0.01]: met (beats it; the "
        "interval's upper end is -0.0500, goal below 0)" in goals
    )
    assert (
        "captures at least 0.5 of the headroom: met (share 0.60 [0.50, 0.70], +0.10 from" in goals
    )
    assert "no test episode leaves the band: not met (1 of 100 left it)" in goals
    assert (
        "ties or beats the best calibrated rule threshold [tracking_error=0.01] with the "
        "interval's upper end at most +0.5% of its cost (+0.0016): met (beats it; upper end "
        "-0.0500, -0.0516 from the limit)" in goals
    )


def test_a_goal_not_met_says_by_how_much() -> None:
    tie = stats.PairedDifference(0.001, -0.002, 0.004, 2, 50)
    learner = headroom.LearnerHeadroom(
        "imitation (selected)",
        "2",
        0.3,
        0.401,
        0,
        100,
        tie,
        tie,
        stats.ShareCaptured(0.1, -0.2, 0.3, 2, 50),
    )
    at_001 = headroom.Headroom(0.001, "rule", 0.4, 0.39, math.nan, tie, (learner,))
    (line,) = headroom.goal_lines(at_001)[1:]
    assert "not met (ties it; upper end +0.0040, +0.0020 from the limit)" in line
    at_01 = replace(at_001, rho_c=0.01)
    lines = "\n".join(headroom.goal_lines(at_01))
    assert "beats the best calibrated rule rule: not met (ties it" in lines
    assert "not met (share 0.10 [-0.20, 0.30], -0.40 from the goal)" in lines
    assert headroom.goal_lines(replace(at_001, rho_c=0.1)) == []


def _builds_line(grid: Grid, tmp_path: Path) -> str:
    """Export ``grid`` (sweeps 1 to 3) through the API and return the report's builds line."""
    seen: list[httpx.URL] = []
    with httpx.Client(base_url="http://server", transport=_server(grid, seen)) as client:
        runs, episodes = loading.export_csvs(client, [1, 2, 3], tmp_path / "results")
    exported = json.loads((tmp_path / "results" / loading.SOLVER_BUILDS_JSON).read_text())
    assert exported == grid.builds
    text = command.render(runs, episodes, tmp_path / "results.md", MACHINE)
    return next(x for x in text.splitlines() if x.startswith("Solver builds"))


def test_solver_builds_are_exported_and_where_baselines_differ_is_said(tmp_path: Path) -> None:
    grid = _grid()
    # 17 succeeded runs (16 of the Table I grid, 1 of the extended grid); sweep 3 runs the
    # Table I grid again: its always run is a replicate of sweep 1's, counted (18)
    rerun = grid.baseline("always", 0.0, 0.12, 0.10, 0.05, sweep=3)
    for run in grid.runs:
        if run["status"] == "succeeded":
            grid.builds[str(run["id"])] = {"mpc_backend": "compiled", "ipopt_backend": "compiled"}
    line = _builds_line(grid, tmp_path / "same")
    assert "mpc compiled + ipopt compiled: 18 runs (sweeps 1, 2, 3)" in line
    assert line.endswith("no baseline name ran on more than one build.")
    grid.builds[str(rerun)] = {"mpc_backend": "python", "ipopt_backend": "casadi"}
    line = _builds_line(grid, tmp_path / "mixed")
    assert "mpc compiled + ipopt compiled: 17 runs (sweeps 1, 2)" in line
    assert "mpc python + ipopt casadi: 1 run (sweeps 3)" in line
    assert "1 baseline name ran on more than one build, so its replicates may differ: " in line
    assert f"`{grid.runs[rerun - 1]['name']}`" in line
    # an export without the record (older runs): no line at all
    del grid.builds[str(rerun)]
    grid.builds.clear()
    runs, episodes = grid.write(tmp_path / "none")
    assert "Solver builds" not in command.render(runs, episodes, tmp_path / "r.md", MACHINE)

"""``empc report`` (worker.results_report) on synthetic CSVs whose every number is known.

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

import csv
import io
import math
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pandas as pd
import pytest

from worker import results_report as report
from worker.cli import SUBCOMMANDS, build_parser
from worker.cli import main as cli_main
from worker.config.grids import GRID_TEST_STARTS, GRID_VALIDATION_STARTS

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
    "return",
    "cost",
    "A_f",
    "E_mpc",
    "mpc_solves",
    "mpc_time_s",
    "wall_time_s",
    "cost_std",
    "A_f_std",
    "E_mpc_std",
    "outcome_ok",
    "outcome_off_path",
    "outcome_left_band",
    "validation_cost",
    "best_cost",
    "best_A_f",
    "best_E_mpc",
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
    ) -> int:
        run_id = len(self.runs) + 1
        label = _method(algorithm, setting) if method is None else method
        self.runs.append(
            {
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
                "tags": "table-i",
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
    ) -> int:
        run_id = self.run(algorithm, rho_c, setting=setting, validation=validation)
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
        runs = directory / report.RUNS_CSV
        episodes = directory / report.EPISODES_CSV
        pd.DataFrame(self.runs, columns=list(RUN_COLUMNS)).to_csv(runs, index=False)
        pd.DataFrame(self.episodes, columns=list(EPISODE_COLUMNS)).to_csv(episodes, index=False)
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
    grid.run("ddqn", 0.01, sweep=2, method="", wall_time_s=120.0)
    return grid


@pytest.fixture()
def rendered(tmp_path: Path) -> tuple[str, Path]:
    runs, episodes = _grid().write(tmp_path / "csv")
    output = tmp_path / "docs" / "results.md"
    return report.render(runs, episodes, output, MACHINE), output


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


# --- statistics --------------------------------------------------------------------------------


def test_summarize_mean_sample_std_median_and_quartiles() -> None:
    spread = report.summarize([4.0, 1.0, 3.0, 2.0])
    assert (spread.n, spread.mean, spread.median, spread.q25, spread.q75) == (
        4,
        2.5,
        2.5,
        1.75,
        3.25,
    )
    assert spread.std == pytest.approx(math.sqrt(5 / 3))
    assert math.isnan(report.summarize([1.0]).std)
    assert report.summarize([]).n == 0


def test_outcome_counts_and_unknown_outcome() -> None:
    outcomes = ["ok", "left_band", "ok", "off_path", "ok"]
    assert report.outcome_counts(outcomes) == (3, 1, 1)
    with pytest.raises(ValueError, match="diverged"):
        report.outcome_counts(["ok", "diverged"])


def test_choose_by_validation_ignores_missing_costs() -> None:
    assert report.choose_by_validation({"a": 0.3, "b": 0.1, "c": math.nan}) == "b"
    assert report.choose_by_validation({"b": 0.2, "a": 0.2}) == "a"  # ties: first in order
    assert report.choose_by_validation({"a": math.nan}) is None
    assert report.choose_by_validation({}) is None


def test_paired_costs_align_starts_by_index() -> None:
    learner = pd.DataFrame(
        {"run_id": [2, 1, 1, 2, 1, 2], "index": [1, 0, 1, 0, 2, 2], "cost": [4, 1, 2, 3, 5, 6]}
    )
    baseline = pd.DataFrame({"index": [1, 0], "cost": [0.5, 0.25]})  # start 2 not scored
    costs, reference = report.paired_costs(learner, baseline)
    np.testing.assert_array_equal(costs, [[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(reference, [0.25, 0.5])


def test_paired_bootstrap_constant_difference_is_exact() -> None:
    costs = np.array([[1.1, 2.1, 3.1], [1.1, 2.1, 3.1]])
    d = report.paired_bootstrap(costs, np.array([1.0, 2.0, 3.0]))
    assert (d.n_seeds, d.n_starts) == (2, 3)
    assert d.mean == pytest.approx(0.1)
    assert d.low == pytest.approx(0.1) and d.high == pytest.approx(0.1)
    assert d.excludes_zero


def test_paired_bootstrap_resamples_seeds_too() -> None:
    # Seeds differ, starts do not: a bootstrap over starts alone would give a zero-width
    # interval. Resampled seeds give means 0, 0.5 or 1 (1/4, 1/2, 1/4): the interval is [0, 1].
    costs = np.array([[0.0] * 10, [1.0] * 10])
    d = report.paired_bootstrap(costs, np.zeros(10))
    assert d.mean == pytest.approx(0.5)
    assert (d.low, d.high) == (0.0, 1.0)
    assert not d.excludes_zero


def test_paired_bootstrap_sign_and_reproducibility() -> None:
    rng = np.random.default_rng(1)
    baseline = rng.uniform(0.1, 0.2, 30)
    cheaper = baseline - 0.05 + rng.normal(0, 0.01, (3, 30))  # every seed clearly cheaper
    d = report.paired_bootstrap(cheaper, baseline)
    assert d.high < 0 and d.excludes_zero
    assert report.paired_bootstrap(cheaper, baseline) == d  # fixed generator seed
    noise = baseline + np.array([[0.05, -0.05] * 15])
    assert not report.paired_bootstrap(noise, baseline).excludes_zero
    with pytest.raises(ValueError):
        report.paired_bootstrap(np.zeros((0, 3)), np.zeros(3))
    with pytest.raises(ValueError):
        report.paired_bootstrap(np.zeros((2, 3)), np.zeros(2))


def test_claims_are_stated_only_where_the_interval_excludes_zero() -> None:
    def comparison(low: float, high: float) -> report.Comparison:
        d = report.PairedDifference((low + high) / 2, low, high, 5, 50)
        return report.Comparison(0.01, "PPO (final)", "periodic [k3]", "calibrated", d)

    assert report.claim(comparison(-0.2, -0.1)).startswith(
        "PPO (final) is cheaper than periodic [k3] at rho_c=0.01"
    )
    assert report.claim(comparison(0.1, 0.2)).startswith(
        "PPO (final) costs more than periodic [k3] at rho_c=0.01"
    )
    assert report.claim(comparison(-0.1, 0.2)) == (
        "PPO (final) vs periodic [k3] at rho_c=0.01: no difference shown "
        "(interval [-0.1000, +0.2000] contains 0)."
    )


# --- calibration and the rendered report -------------------------------------------------------


def test_calibration_picks_by_validation_cost_not_test_cost(tmp_path: Path) -> None:
    runs, episodes = _grid().write(tmp_path)
    data = report.prepare(report.load_runs(runs), report.load_episodes(episodes))
    at_zero = report.calibrate(data, 0.0)
    # k3 and state_deviation=0.1 are cheaper on the test starts (and on x0): not chosen
    assert at_zero.periodic == _method("periodic", "k2")
    assert at_zero.threshold == _method("threshold", "tracking_error=0.01")
    assert at_zero.calibrated == _method("periodic", "k2")
    assert at_zero.always == _method("always")
    at_one = report.calibrate(data, 0.01)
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
    for algorithm in report.TABLE_ONE_LEARNERS:
        for rho_c in report.TABLE_ONE_RHO_C:
            for seed in range(5):
                grid.run(algorithm, rho_c, seed=seed)
    runs, episodes = grid.write(tmp_path)
    text = report.render(runs, episodes, tmp_path / "results.md", MACHINE)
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
    expected = f"{ppo.mean():.3f} ± {ppo.std(ddof=1):.3f}"
    assert _row(robust, "0", "PPO (final)").startswith(
        f"| 0 | PPO (final) | 2 | 0.120 | {expected} | "
    )
    assert "| 95/2/3 of 100 |" in _row(robust, "0", "PPO (final)")
    assert "| 40/5/5 of 50 |" in _row(robust, "0", "DDQN (final)")
    assert _row(robust, "0", "PPO (selected)").startswith("| 0 | PPO (selected) | 2 | — | 0.220 ")
    # the always run's older attempt (cost 9) and the failed PPO run (cost 0) are left out
    assert _row(robust, "0", "always (k1)").startswith("| 0 | always (k1) | 1 | 0.120 | 0.120 ")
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
    assert "no learner beats the calibrated baseline periodic [k2]" in line_zero
    assert "misses it by a mean paired difference of +0.0100" in line_zero
    line_one = next(line for line in short.splitlines() if line.startswith("- **rho_c = 0.01**"))
    assert "lowest test cost PPO (selected) (0.330)" in line_one
    assert (
        "beats the calibrated baseline threshold [tracking_error=0.01] with an interval below 0: "
        "PPO (selected) ([-0.1000, -0.0800])." in line_one
    )


def test_figure_timing_other_runs_and_regenerate(rendered: tuple[str, Path]) -> None:
    text, output = rendered
    figure = output.parent / "results" / "tradeoff.png"
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 10_000
    assert "![A_f vs E_mpc](results/tradeoff.png)" in text
    timing = _section(text, "Timing")
    # PPO 4 x 600 s, DDQN 2 x 300 s, 10 baselines x 60 s; the failed run's 999 s left out
    assert _row(timing, "1") == (
        "| 1 | 60.0 | 120.0 | always 2.0, ddqn 10.0, periodic 4.0, ppo 40.0, threshold 4.0 |"
    )
    assert _row(timing, "2").startswith("| 2 | 2.0 | 60.0 |")
    other = _section(text, "Runs outside the Table I grid")
    assert _row(other, "ddqn[k-obs,rand20]") == "| ddqn[k-obs,rand20] | 0.01 | 1 | 1.000 |"
    regenerate = _section(text, "How to regenerate")
    assert ".venv/bin/empc reproduce --grid table1 --seeds 5 --workers 2" in regenerate
    assert ".venv/bin/empc serve --port 8000 --workers 0 &" in regenerate
    assert ".venv/bin/empc report --api http://127.0.0.1:8000 --sweep 1 --sweep 2" in regenerate
    assert "superseded" in _section(text, "Protocol")


def test_empty_export_says_no_runs(tmp_path: Path) -> None:
    runs, episodes = Grid().write(tmp_path)
    text = report.render(runs, episodes, tmp_path / "results.md", MACHINE)
    for title in (
        "Completeness",
        "In short",
        "Table I under the authors' protocol",
        "Robust protocol",
        "Paired differences",
        "Trade-off",
        "Timing",
        "Runs outside the Table I grid",
    ):
        assert "No runs." in _section(text, title), title
    assert not (tmp_path / "results" / "tradeoff.png").exists()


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
        runs, episodes = report.export_csvs(client, [1, 2], tmp_path / "results")
    assert (runs, episodes) == (
        tmp_path / "results" / "runs.csv",
        tmp_path / "results" / "evaluation_episodes.csv",
    )
    assert [(u.path, dict(u.params)) for u in seen] == [
        ("/api/runs.csv", {"sweep_id": "1", "limit": "100000"}),
        ("/api/runs.csv", {"sweep_id": "2", "limit": "100000"}),
        ("/api/evaluation_episodes.csv", {"sweep_id": "1"}),
        ("/api/evaluation_episodes.csv", {"sweep_id": "2"}),
    ]
    exported = pd.read_csv(runs, dtype=str, keep_default_na=False)
    assert len(exported) == len(grid.runs) and list(exported.columns) == list(RUN_COLUMNS)
    assert exported.loc[exported["status"] == "queued", "finished_at"].tolist() == [""]
    assert len(pd.read_csv(episodes)) == len(grid.episodes)
    direct = _grid().write(tmp_path / "direct")
    output = tmp_path / "results.md"
    from_export = report.render(runs, episodes, output, MACHINE)
    from_direct = report.render(*direct, output, MACHINE)
    strip = [line for line in from_export.splitlines() if not line.startswith("Generated by")]
    assert strip == [line for line in from_direct.splitlines() if not line.startswith("Generated")]


def test_export_fails_on_a_server_error(tmp_path: Path) -> None:
    transport = httpx.MockTransport(lambda request: httpx.Response(500))
    with (
        httpx.Client(base_url="http://server", transport=transport) as client,
        pytest.raises(httpx.HTTPStatusError),
    ):
        report.export_csvs(client, [1], tmp_path)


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
        "worker.results_report",
        "Render docs/results.md from a sweep's exported CSVs.",
    )
    args = build_parser(["report"]).parse_args(["report", "--csv-dir", "x", "--sweep", "3"])
    assert args.sweep == [3] and args.output == Path("docs/results.md")
    for package in ("backend", "db"):
        for path in (ROOT / package).rglob("*.py"):
            assert "results_report" not in path.read_text(), path
    assert not (ROOT / "docs" / "generate_results.py").exists()

"""docs/generate_results.py on a small synthetic runs.csv: the numbers in the rendered tables."""

from __future__ import annotations

import importlib.util
import io
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import httpx
import pandas as pd
import pytest

from backend.routers.exports import RUN_COLUMNS as COLUMNS  # the columns of /api/runs.csv

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture()
def report(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "generate_results", ROOT / "docs/generate_results.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "generate_results", module)  # dataclasses look it up
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "RESULTS_DIR", tmp_path / "results")
    (tmp_path / "results").mkdir()
    return module


def _run(
    run_id: int,
    name: str,
    algorithm: str,
    rho_c: float,
    cost: float,
    a_f: float,
    e_mpc: float,
    mpc_time_s: float,
    *,
    seed: int = 0,
    sweep: int = 1,
    tags: str = "table-i",
    status: str = "succeeded",
    spread: tuple[float, float, float] | None = None,
) -> dict[str, Any]:
    """One row of runs.csv; ``spread``: (cost, A_f, E_mpc) std over the run's episodes."""
    cost_std, a_f_std, e_mpc_std = spread if spread is not None else (None, None, None)
    return {
        "id": run_id,
        "name": f"{name} rho_c={rho_c:g} seed={seed}",
        "algorithm": algorithm,
        "status": status,
        "progress": 1.0,
        "rho_c": rho_c,
        "seed": seed,
        "total_steps": 100,
        "return": -cost,
        "cost": cost,
        "A_f": a_f,
        "E_mpc": e_mpc,
        "mpc_solves": 100 * a_f,
        "mpc_time_s": mpc_time_s,
        "wall_time_s": 10.0,
        "cost_std": cost_std,
        "A_f_std": a_f_std,
        "E_mpc_std": e_mpc_std,
        "tags": tags,
        "sweep_id": sweep,
        "created_at": "2026-12-12T00:00:00Z",
        "started_at": "2026-12-12T00:00:01Z",
        "finished_at": "2026-12-12T00:10:00Z",
        "error": "",
    }


def _table_one() -> list[dict[str, Any]]:
    return [
        _run(1, "always", "always", 0.0, 0.05, 1.0, 0.05, 2.0),
        _run(2, "periodic[k2]", "periodic", 0.0, 0.06, 0.5, 0.06, 1.0),
        _run(3, "periodic[k5]", "periodic", 0.0, 0.07, 0.2, 0.07, 0.4),
        _run(4, "ddqn", "ddqn", 0.0, 0.055, 0.8, 0.055, 1.5),
        _run(5, "ddqn", "ddqn", 0.0, 0.065, 0.2, 0.065, 0.5, seed=1),
        _run(6, "always", "always", 0.01, 1.05, 1.0, 0.05, 2.0),
        _run(7, "ddqn", "ddqn", 0.01, 0.6, 0.5, 0.1, 1.2),
        _run(8, "threshold[tracking_error=0.01]", "threshold", 0.0, 1.6, 0.1, 1.6, 0.2),
    ]


def _extended() -> list[dict[str, Any]]:
    sweep: dict[str, Any] = {"sweep": 2, "tags": "extended;baseline;rho-sweep"}
    learner: dict[str, Any] = {"sweep": 2, "tags": "extended;learner;rho-sweep"}
    ablation: dict[str, Any] = {"sweep": 2, "tags": "extended;learner;ablation"}
    return [
        _run(101, "always[rand20]", "always", 0.0, 0.08, 1.0, 0.08, 3.0, **sweep),
        _run(102, "always[rand20]", "always", 0.1, 10.08, 1.0, 0.08, 3.0, **sweep),
        _run(103, "periodic[k5,rand20]", "periodic", 0.0, 0.1, 0.2, 0.1, 0.6, **sweep),
        _run(104, "periodic[k5,rand20]", "periodic", 0.1, 2.1, 0.2, 0.1, 0.6, **sweep),
        _run(105, "ddqn_lstm_per[rand20]", "ddqn_lstm_per", 0.0, 0.09, 0.9, 0.09, 2.5, **learner),
        _run(
            106,
            "ddqn_lstm_per[rand20]",
            "ddqn_lstm_per",
            0.0,
            0.09,
            0.7,
            0.07,
            2.1,
            seed=1,
            **learner,
        ),
        _run(107, "ddqn_lstm_per[rand20]", "ddqn_lstm_per", 0.1, 1.0, 0.1, 0.3, 0.5, **learner),
        _run(
            108,
            "ddqn_lstm_per[rand20]",
            "ddqn_lstm_per",
            0.1,
            1.2,
            0.3,
            0.5,
            0.9,
            seed=1,
            **learner,
        ),
        _run(109, "ddqn[rand20]", "ddqn", 0.01, 2.0, 0.4, 1.0, 1.0, spread=(1, 0.1, 0), **ablation),
        _run(
            110,
            "ddqn[rand20]",
            "ddqn",
            0.01,
            4.0,
            0.6,
            2.0,
            1.4,
            seed=1,
            spread=(1, 0.1, 0),
            **ablation,
        ),
        _run(111, "ddqn[k-obs,rand20]", "ddqn", 0.01, 0.5, 0.3, 0.1, 0.8, **ablation),
        _run(112, "ddqn[k-obs,rand20]", "ddqn", 0.01, 0.7, 0.5, 0.1, 1.2, seed=1, **ablation),
        _run(
            114,
            "always[rand20]",
            "always",
            0.01,
            1.08,
            1.0,
            0.08,
            3.0,
            sweep=2,
            tags="extended;baseline;ablation",
        ),
        _run(
            113, "ppo[k-obs,rand20]", "ppo", 0.01, 0.5, 0.3, 0.1, 0.8, status="failed", **ablation
        ),
    ]


def _write(path: Path, rows: list[dict[str, Any]]) -> Path:
    pd.DataFrame(rows, columns=COLUMNS).to_csv(path, index=False)
    return path


def _section(text: str, heading: str) -> list[str]:
    start = text.index(f"## {heading}")
    end = text.find("\n## ", start + 3)
    return text[start : end if end >= 0 else None].splitlines()


def test_table_one_output_is_unchanged_by_extended_runs(report: ModuleType, tmp_path: Path) -> None:
    alone = report.render(_write(tmp_path / "t1.csv", _table_one()), "test machine")
    both = report.render(_write(tmp_path / "both.csv", _table_one() + _extended()), "test machine")
    for heading in ("Table I: measured beside the paper", "Baselines beyond the paper"):
        assert _section(alone, heading) == _section(both, heading)
    table = _section(both, "Table I: measured beside the paper")
    assert (
        "| 0 | DDQN | 2 | 0.060 ± 0.005 | 0.056 | 0.060 | 0 | 0.500 ± 0.300 | 0.902 | 0.060 ± 0.005 | 0.056 |"
        in table
    )
    # Table I alone has no extended sections, but does get the time saved against always.
    assert "## Ablation" not in alone and "## rho_c sweep" not in alone
    assert "## MPC wall time saved against always-triggering" in alone


def test_claims_compare_the_best_learner_with_the_best_fixed_schedule(
    report: ModuleType, tmp_path: Path
) -> None:
    rows = [
        _run(1, "periodic[k2]", "periodic", 0.0, 0.05, 0.5, 0.05, 1.0),
        _run(2, "periodic[k5]", "periodic", 0.0, 0.09, 0.2, 0.09, 0.4),
        _run(3, "ddqn", "ddqn", 0.0, 0.07, 0.8, 0.07, 1.5),
        _run(4, "periodic[k5]", "periodic", 0.01, 1.0, 0.2, 0.8, 0.4),
        _run(5, "ddqn", "ddqn", 0.01, 0.6, 0.5, 0.1, 1.2),
    ]
    text = report.render(_write(tmp_path / "runs.csv", rows), "m")
    claims = _section(text, "The paper's claims, checked")
    assert any(
        row.startswith("- rho_c = 0 (not a claim")
        and "(DDQN, 0.070) **does not beat**" in row
        and "periodic [k2] (0.050)" in row
        for row in claims
    )
    assert any(
        row.startswith("- rho_c = 0.01 (not a claim")
        and "**beats**" in row
        and "periodic [k5] (1.000)" in row
        for row in claims
    )


def test_mpc_time_saved_per_protocol_and_rho(report: ModuleType, tmp_path: Path) -> None:
    text = report.render(_write(tmp_path / "runs.csv", _table_one() + _extended()), "m")
    rows = _section(text, "MPC wall time saved against always-triggering")
    # ddqn: 1.5 and 0.5 s against always's 2.0 s: saved 0.5 and 1.5, mean 1.0 ± 0.5 (50 %);
    # from solve counts: (100 - 80) and (100 - 20) solves x always's 0.02 s per solve.
    assert (
        "| 1 deterministic | 0 | DDQN | 2 | 1.000 ± 0.500 | 2.000 | 1.000 ± 0.500 | 50 | "
        "1.000 ± 0.600 |" in rows
    )
    # periodic is shown at its lowest-cost period (k2: cost 0.06 < k5: 0.07).
    assert (
        "| 1 deterministic | 0 | periodic [k2] | 1 | 1.000 | 2.000 | 1.000 | 50 | 1.000 |" in rows
    )
    assert "| 1 deterministic | 0.01 | DDQN | 1 | 1.200 | 2.000 | 0.800 | 40 | 1.000 |" in rows
    # The extended grid compares against its own (randomised) always run: 3.0 s.
    assert (
        "| 1 deterministic + 20 randomised | 0.1 | DDQN+LSTM+PER | 2 | 0.700 ± 0.200 | 3.000 | "
        "2.300 ± 0.200 | 77 | 2.400 ± 0.300 |" in rows
    )
    # The ablation's cells against the extended grid's always run at their rho_c.
    assert (
        "| 1 deterministic + 20 randomised | 0.01 | DDQN + steps-since-event | 2 | 1.000 ± 0.200 | "
        "3.000 | 2.000 ± 0.200 | 67 | 1.800 ± 0.300 |" in rows
    )
    assert (
        "| 1 deterministic + 20 randomised | 0.01 | DDQN | 2 | 1.200 ± 0.200 | 3.000 | "
        "1.800 ± 0.200 | 60 | 1.500 ± 0.300 |" in rows
    )
    # No always run at rho_c = 0.1 in the Table I grid: no deterministic rows there.
    assert not any(row.startswith("| 1 deterministic | 0.1 |") for row in rows)


def test_rho_sweep_table_front_and_figure(report: ModuleType, tmp_path: Path) -> None:
    text = report.render(_write(tmp_path / "runs.csv", _table_one() + _extended()), "m")
    rows = _section(text, "rho_c sweep: the A_f vs E_mpc trade-off")
    assert "| DDQN+LSTM+PER | 0 | 2 | 0.090 ± 0.000 | 0.800 ± 0.100 | 0.080 ± 0.010 | yes |" in rows
    assert (
        "| DDQN+LSTM+PER | 0.1 | 2 | 1.100 ± 0.100 | 0.200 ± 0.100 | 0.400 ± 0.100 | no |" in rows
    )
    # periodic k5 (A_f 0.2, E_mpc 0.1) dominates DDQN+LSTM+PER at rho_c = 0.1 (0.2, 0.4).
    assert "| periodic [k5] | 0 | 1 | 0.100 | 0.200 | 0.100 | yes |" in rows
    # always (1.0, 0.08) is dominated by DDQN+LSTM+PER at rho_c = 0 (0.8, 0.08).
    assert "| always (time-triggered) | 0 | 1 | 0.080 | 1.000 | 0.080 | no |" in rows
    # The ablation runs (tag "ablation") are not part of the sweep.
    assert not any("| DDQN |" in row for row in rows)
    assert "![pareto_rho_sweep](results/pareto_rho_sweep.png)" in text
    assert (tmp_path / "results" / "pareto_rho_sweep.png").stat().st_size > 10_000


def test_ablation_pairs_with_and_without_the_observation(
    report: ModuleType, tmp_path: Path
) -> None:
    text = report.render(_write(tmp_path / "runs.csv", _table_one() + _extended()), "m")
    rows = _section(text, "Ablation: observing steps-since-last-event")
    assert (
        "| 0.01 | DDQN | 2 / 2 | 3.000 ± 1.000 | 0.600 ± 0.100 | 0.500 ± 0.100 | 0.400 ± 0.100 | "
        "1.500 ± 0.500 | 0.100 ± 0.000 |" in rows
    )
    assert (
        "- Observing steps-since-event lowers the mean cost in **1 of 1** (algorithm, rho_c) cells."
        in rows
    )
    assert not any("| PPO |" in row for row in rows), "a failed run has no pair"
    assert "1 run(s) did not succeed and are left out: 113" in text


def test_robustness_note_compares_deterministic_and_randomised(
    report: ModuleType, tmp_path: Path
) -> None:
    text = report.render(_write(tmp_path / "runs.csv", _table_one() + _extended()), "m")
    rows = _section(text, "Robustness: randomised initial states")
    assert any("plus 20 episodes from randomised initial states" in row for row in rows)
    # runs without a stored spread fall back to the std over seeds, flagged with a dagger
    always = "| 0 | always (time-triggered) | 1 | 0.050 | 0.080 ± 0.000 † | 1.000 | 1.000 ± 0.000 †"
    assert any(row.startswith(always) for row in rows)
    assert any(row.startswith("†") for row in rows)
    # pooled over seeds: sqrt(mean of per-run variances + variance of per-run means)
    assert (
        "| 0.01 | DDQN | 2 | 0.600 | 3.000 ± 1.414 | 0.500 | 0.500 ± 0.141 | 0.100 | 1.500 ± 0.500 |"
        in rows
    )
    assert any(row.startswith("| 0.1 | always (time-triggered) | 1 | — | 10.080") for row in rows)


def test_how_to_regenerate_names_the_commands_and_sweeps(
    report: ModuleType, tmp_path: Path
) -> None:
    text = report.render(_write(tmp_path / "runs.csv", _table_one() + _extended()), "m")
    rows = _section(text, "How to regenerate")
    # the seed counts are the data's: 2 seeds per learner cell in both synthetic grids
    assert ".venv/bin/empc reproduce --budget paper --seeds 2" in rows
    assert any("--grid extended" in row and row.endswith("--seeds 2") for row in rows)
    assert any(row.endswith("--api http://127.0.0.1:8000 --sweep 1 --sweep 2") for row in rows)


def test_export_merges_several_sweeps(
    report: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    by_sweep = {1: _table_one(), 2: _extended()}

    def fake_get(
        url: str, params: dict[str, Any] | None = None, timeout: float = 0
    ) -> httpx.Response:
        if url.endswith("/api/runs.csv") and params is not None:
            buffer = io.StringIO()
            pd.DataFrame(by_sweep[params["sweep_id"]], columns=COLUMNS).to_csv(buffer, index=False)
            return httpx.Response(
                200, content=buffer.getvalue().encode(), request=httpx.Request("GET", url)
            )
        return httpx.Response(404, request=httpx.Request("GET", url))

    monkeypatch.setattr(httpx, "get", fake_get)
    runs_csv = report.export_from_api("http://api", [1, 2])
    merged = pd.read_csv(runs_csv)
    assert sorted(merged["id"]) == sorted(r["id"] for r in _table_one() + _extended())


def test_unfinished_sweep_is_flagged_as_partial(report: ModuleType, tmp_path: Path) -> None:
    finished = report.render(_write(tmp_path / "done.csv", _table_one()), "m")
    assert "Partial results" not in finished
    rows = _table_one()
    rows[6] = {**rows[6], "status": "running", "cost": None, "A_f": None, "E_mpc": None}
    rows.append({**_run(9, "ddqn", "ddqn", 0.01, 0.0, 0.0, 0.0, 0.0, seed=1), "status": "queued"})
    partial = report.render(_write(tmp_path / "partial.csv", rows), "m")
    assert "**Partial results: 7 of 9 runs have succeeded; 2 are still queued or running" in partial


def test_diverged_seeds_are_counted_and_the_median_resists_them(
    report: ModuleType, tmp_path: Path
) -> None:
    rows = [
        _run(1, "always", "always", 0.0, 0.058, 1.0, 0.058, 2.0),
        _run(2, "ppo", "ppo", 0.0, 0.058, 0.9, 0.058, 1.8),
        _run(3, "ppo", "ppo", 0.0, 0.060, 0.9, 0.060, 1.8, seed=1),
        _run(4, "ppo", "ppo", 0.0, 300.0, 0.1, 300.0, 0.2, seed=2),  # left the path
        _run(5, "sac", "sac", 0.0, 0.07, 0.9, 0.07, 1.8),
    ]
    text = report.render(_write(tmp_path / "runs.csv", rows), "m")
    table = _section(text, "Table I: measured beside the paper")
    ppo = next(row for row in table if row.startswith("| 0 | PPO |"))
    cells = [c.strip() for c in ppo.strip("|").split("|")]
    assert cells[2] == "3" and cells[5] == "0.060" and cells[6] == "1", cells
    claims = _section(text, "The paper's claims, checked")
    # by mean SAC wins (0.07 < 100); by median PPO does (0.060 < 0.07)
    assert any("measured best is SAC" in row for row in claims)
    assert any("by median cost" in row and "is PPO (0.060" in row for row in claims)
    assert not any("fixed schedule" in row for row in claims), "no periodic run in this CSV"
    differences = _section(text, "What differs from the paper, and why")
    assert any("1 of 4 learner runs" in row and "PPO 1/3" in row for row in differences)


def test_always_reference_pools_its_runs_over_rho_c(report: ModuleType, tmp_path: Path) -> None:
    rows = [
        _run(1, "always", "always", 0.0, 0.058, 1.0, 0.058, 2.0),
        _run(2, "always", "always", 0.01, 1.058, 1.0, 0.058, 4.0),  # same loop, a busier moment
        _run(3, "ddqn", "ddqn", 0.01, 0.5, 0.5, 0.1, 1.0),
    ]
    text = report.render(_write(tmp_path / "runs.csv", rows), "m")
    saved = _section(text, "MPC wall time saved against always-triggering")
    # reference (2 + 4) / 2 = 3 s and 100 solves: 50 solves avoided x 0.03 s = 1.5 s
    assert "| 1 deterministic | 0.01 | DDQN | 1 | 1.000 | 3.000 | 2.000 | 67 | 1.500 |" in saved


def test_timing_per_sweep_and_extrapolated_to_three_seeds(
    report: ModuleType, tmp_path: Path
) -> None:
    text = report.render(_write(tmp_path / "runs.csv", _table_one() + _extended()), "m")
    lines = [line for line in text.splitlines() if line.startswith("- The ")]
    table_one = next(line for line in lines if line.startswith("- The Table I grid took"))
    extended = next(line for line in lines if line.startswith("- The extended grid took"))
    # every synthetic run took 10 s: Table I 8 runs = 80 s, of which 3 ddqn runs: 50 + 30 x 3/2 s
    assert "1.3 worker-minutes" in table_one
    assert "about 1 min on 2 workers (learner time x 3/2)" in table_one
    assert "With 3 seeds instead of 2" in extended


def test_best_evaluation_table_reads_the_exported_best_evaluations(
    report: ModuleType, tmp_path: Path
) -> None:
    from worker.config import GRID_EVAL_EVERY_EPISODES

    assert report.GRID_EVAL_EVERY_EPISODES == GRID_EVAL_EVERY_EPISODES
    runs_csv = _write(tmp_path / "runs.csv", _table_one())
    assert "best evaluation during training" not in report.render(runs_csv, "m")
    best = [
        {"id": 4, "evaluations": 20, "best_episode": 99, "best_cost": 0.05, "best_A_f": 0.7,
         "best_E_mpc": 0.05},
        {"id": 5, "evaluations": 20, "best_episode": 49, "best_cost": 0.07, "best_A_f": 0.5,
         "best_E_mpc": 0.06},
        {"id": 7, "evaluations": 20, "best_episode": 9, "best_cost": 0.4, "best_A_f": 0.3,
         "best_E_mpc": 0.1},
    ]  # fmt: skip
    pd.DataFrame(best).to_csv(tmp_path / report.BEST_EVALUATIONS_CSV, index=False)
    rows = _section(
        report.render(runs_csv, "m"), "Learners at their best evaluation during training"
    )
    # ddqn at rho_c = 0: best 0.05 and 0.07 -> 0.060 ± 0.010; final 0.055 and 0.065
    assert (
        "| 0 | DDQN | 2 | 0.060 ± 0.010 | 0.060 ± 0.005 | 0.056 | 0.600 ± 0.100 | 0.055 ± 0.005 |"
        in rows
    )
    assert "| 0.01 | DDQN | 1 | 0.400 | 0.600 | 0.627 | 0.300 | 0.100 |" in rows


def test_export_collects_each_learner_runs_best_evaluation(
    report: ModuleType, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    episodes = (
        "episode,env_step,train_return,A_f,E_mpc,length,eval_return,cost,eval_A_f,eval_E_mpc,"
        "mpc_solves,mpc_time_s\n"
        "0,100,-1,1,1,100,,,,,,\n"
        "24,2500,-1,1,1,100,-0.3,0.3,0.5,0.2,50,0.1\n"
        "49,5000,-1,1,1,100,-0.1,0.1,0.6,0.05,60,0.1\n"
        "74,7500,-1,1,1,100,-9,9,0.1,9,10,0.1\n"
    )

    def fake_get(
        url: str, params: dict[str, Any] | None = None, timeout: float = 0
    ) -> httpx.Response:
        request = httpx.Request("GET", url)
        if url.endswith("/api/runs.csv"):
            buffer = io.StringIO()
            pd.DataFrame(_table_one(), columns=COLUMNS).to_csv(buffer, index=False)
            return httpx.Response(200, content=buffer.getvalue().encode(), request=request)
        if url.endswith("/api/runs/4/episodes.csv"):
            return httpx.Response(200, content=episodes.encode(), request=request)
        return httpx.Response(404, request=request)

    monkeypatch.setattr(httpx, "get", fake_get)
    runs_csv = report.export_from_api("http://api", [1])
    best = pd.read_csv(runs_csv.parent / report.BEST_EVALUATIONS_CSV)
    # only run 4 answered; its best of three evaluations is episode 49
    assert best.to_dict("records") == [
        {"id": 4, "evaluations": 3, "best_episode": 49, "best_cost": 0.1, "best_A_f": 0.6,
         "best_E_mpc": 0.05}
    ]  # fmt: skip


def test_in_short_names_the_best_policy_per_rho(report: ModuleType, tmp_path: Path) -> None:
    rows = _section(report.render(_write(tmp_path / "runs.csv", _table_one()), "m"), "In short")
    # rho_c = 0: always 0.05 beats ddqn (0.060) and periodic (k2 0.06)
    zero = next(row for row in rows if row.startswith("- **rho_c = 0**"))
    assert "lowest mean cost always (time-triggered) (0.050 at A_f 1.00)" in zero
    assert (
        "best learner DDQN (0.060 at A_f 0.50)" in zero and "without a diverged seed: DDQN" in zero
    )
    assert any(row.startswith("- **rho_c = 0.01**: lowest mean cost DDQN (0.600") for row in rows)

"""Restoring a grid's finished runs from its CSV export into a database that never held them
(``empc reproduce --restore-from``): the re-exported CSVs equal the originals but for ids."""

from __future__ import annotations

import argparse
import io
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine, update

from backend.app import create_app
from db import queue
from db.engine import make_engine, read_session, upgrade_to_head, write_session
from db.models import EvaluationEpisode, Run, Sweep
from db.restore import RESTORED_KEY, restore_runs
from db.restore_export import ExportMismatch, select_restorable
from db.settings import get_settings
from db.sweeps import PlannedCell, cells_of, ensure_sweep
from tests.api.conftest import claim_run, config_dict, make_settings
from worker.cli import reproduce
from worker.config.grids import plan_sweep

SWEEP = "Reproduce a test grid (short budget)"
# Columns that name rows of one database (or are new per database), not what the run measured.
DATABASE_COLUMNS = ["id", "sweep_id", "source_run_id", "uuid"]


def _episode(set_name: str, index: int, cost: float) -> dict[str, Any]:
    return {"model": "final", "set": set_name, "index": index, "return_": -cost, "cost": cost,
            "A_f": 0.4, "E_mpc": cost - 0.004, "mpc_solves": 40, "mpc_time_s": 0.2,
            "length": 100, "outcome": "ok" if cost < 1 else "off_path"}  # fmt: skip


CELLS = [
    PlannedCell(
        "always rho_c=0.01 seed=0", config_dict("always", rho_c=0.01), ("grid", "baseline")
    ),
    PlannedCell("always rho_c=0.001 seed=1", config_dict("always", rho_c=0.001, seed=1), ("grid",)),
    PlannedCell("never finished", config_dict("always", rho_c=0.1), ("grid",)),
]


def _summary(i: int) -> dict[str, float]:
    return {"return": -0.5, "cost": 0.5 + i, "A_f": 0.4, "E_mpc": 0.1, "mpc_solves": 40.0,
            "mpc_time_s": 0.2, "wall_time_s": 3.0 + i, "validation_cost": 0.45,
            "outcome_ok": 2.0, "outcome_off_path": 1.0, "outcome_left_band": 0.0}  # fmt: skip


def _finish(engine: Engine, cell: PlannedCell, **completed: Any) -> int:
    run_id = queue.enqueue(engine, cell.config, name=cell.name, tags=cell.tags)
    queue.complete(engine, claim_run(engine, run_id), **completed)
    return run_id


def _source_export(
    engine: Engine, client: TestClient, directory: Path, cells: Sequence[PlannedCell] = CELLS[:2]
) -> None:
    """Finish ``cells``' runs in a sweep of ``engine``; export them into ``directory``."""
    ids = [
        _finish(
            engine,
            cell,
            summary=_summary(i),
            evaluation={"action_selection": "greedy"},
            evaluation_episodes=tuple(
                [_episode("test", k, 0.1 * (k + 1) + i) for k in range(3)]
                + [_episode("validation", k, 0.2) for k in range(2)]
            ),
        )
        for i, cell in enumerate(cells)
    ]
    _export(client, _into_sweep(engine, ids, SWEEP), directory)


def _into_sweep(engine: Engine, run_ids: Sequence[int], name: str) -> int:
    """Put the runs into a new sweep ``name``; its id."""
    with write_session(engine) as session:
        sweep = Sweep(name=name, grid={})
        session.add(sweep)
        session.flush()
        session.execute(update(Run).where(Run.id.in_(run_ids)).values(sweep_id=sweep.id))
        return sweep.id


def _export(client: TestClient, sweep_id: int, directory: Path) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    for name in ("runs.csv", "evaluation_episodes.csv"):
        response = client.get(f"/api/{name}", params={"sweep_id": sweep_id})
        assert response.status_code == 200, response.text
        (directory / name).write_bytes(response.content)


def _frame(path: Path, drop: list[str], by: list[str]) -> pd.DataFrame:
    frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    frame = frame.drop(columns=[c for c in drop if c in frame.columns])
    return frame.sort_values(by).reset_index(drop=True)


@pytest.fixture
def fresh(tmp_path: Path) -> tuple[Engine, TestClient]:
    directory = tmp_path / "fresh"
    directory.mkdir()
    engine = make_engine(f"sqlite:///{directory / 'empc.sqlite3'}")
    upgrade_to_head(engine)
    return engine, TestClient(create_app(make_settings(directory), engine))


def test_restored_runs_export_as_the_originals(
    engine: Engine, client: TestClient, fresh: tuple[Engine, TestClient], tmp_path: Path
) -> None:
    original = tmp_path / "original"
    _source_export(engine, client, original)
    selection = select_restorable(CELLS, original)
    assert [r.cell.name for r in selection.runs] == [c.name for c in CELLS[:2]]
    assert selection.not_exported == ["never finished"]

    target, target_client = fresh
    plan = restore_runs(target, SWEEP, {"grid": "test"}, selection.runs)
    assert len(plan.restored) == 2 and plan.already_present == []
    again = restore_runs(target, SWEEP, {"grid": "test"}, select_restorable(CELLS, original).runs)
    assert again.restored == [] and sorted(again.already_present) == sorted(
        c.name for c in CELLS[:2]
    )

    restored = tmp_path / "restored"
    _export(target_client, plan.sweep_id, restored)
    runs_drop = [*DATABASE_COLUMNS, "error"]
    pd.testing.assert_frame_equal(
        _frame(original / "runs.csv", runs_drop, ["name"]),
        _frame(restored / "runs.csv", runs_drop, ["name"]),
    )

    # Episodes pair by run name: map both exports' run ids to names first.
    def named(directory: Path) -> pd.DataFrame:
        names = pd.read_csv(directory / "runs.csv", dtype=str).set_index("id")["name"]
        episodes = pd.read_csv(directory / "evaluation_episodes.csv", dtype=str)
        episodes["run_id"] = episodes["run_id"].map(names)
        return episodes.sort_values(["run_id", "set", "index"]).reset_index(drop=True)

    pd.testing.assert_frame_equal(named(original), named(restored))
    with read_session(target) as session:
        runs = session.query(Run).all()
        assert all(run.environment and RESTORED_KEY in run.environment for run in runs)
        assert all(run.status == "succeeded" and run.attempt == 1 for run in runs)


def test_a_row_that_disagrees_with_the_plan_is_refused_by_name(
    engine: Engine, client: TestClient, fresh: tuple[Engine, TestClient], tmp_path: Path
) -> None:
    original = tmp_path / "original"
    _source_export(engine, client, original)
    runs = pd.read_csv(original / "runs.csv", dtype=str, keep_default_na=False)
    runs.loc[runs["name"] == CELLS[0].name, "seed"] = "7"
    runs.to_csv(original / "runs.csv", index=False)
    with pytest.raises(ExportMismatch, match=r"id \d+: run 'always rho_c=0.01 seed=0' .*seed 7"):
        select_restorable(CELLS, original)


def test_rows_of_other_tags_are_not_taken(
    engine: Engine, client: TestClient, tmp_path: Path
) -> None:
    original = tmp_path / "original"
    _source_export(engine, client, original)
    retagged = [PlannedCell(c.name, c.config, ("another-grid",)) for c in CELLS]
    selection = select_restorable(retagged, original)
    assert selection.runs == [] and len(selection.not_exported) == 3


def test_a_failed_restore_writes_nothing(
    engine: Engine, client: TestClient, fresh: tuple[Engine, TestClient], tmp_path: Path
) -> None:
    original = tmp_path / "original"
    _source_export(engine, client, original)
    episodes = pd.read_csv(original / "evaluation_episodes.csv", dtype=str, keep_default_na=False)
    episodes.loc[episodes.index[-1], "outcome"] = "crashed"
    episodes.to_csv(original / "evaluation_episodes.csv", index=False)
    target, _ = fresh
    selection = select_restorable(CELLS, original)
    with pytest.raises(ValueError, match="outcome 'crashed'"):
        restore_runs(target, SWEEP, {}, selection.runs)
    with read_session(target) as session:
        assert session.query(Run).count() == 0 and session.query(Sweep).count() == 0


@pytest.fixture
def data_dir_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """EMPC_DATA_DIR for ``reproduce.main`` (its settings are cached: cleared around the test)."""
    target = tmp_path / "target"
    monkeypatch.setenv("EMPC_DATA_DIR", str(target))
    get_settings.cache_clear()
    yield target
    get_settings.cache_clear()


def _reproduce(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    reproduce.add_arguments(parser)
    return reproduce.main(parser.parse_args(list(argv)))


def test_restore_only_needs_restore_from(
    capsys: pytest.CaptureFixture[str], data_dir_env: Path
) -> None:
    assert _reproduce("--budget", "short", "--restore-only") == 2
    assert "--restore-only: give --restore-from DIR" in capsys.readouterr().err
    assert _reproduce("--budget", "short", "--restore-from", str(data_dir_env / "none")) == 2
    assert "no such file" in capsys.readouterr().err


def test_the_cli_restores_a_table_one_export_and_queues_only_the_rest(
    engine: Engine, client: TestClient, tmp_path: Path, data_dir_env: Path
) -> None:
    planned = plan_sweep("table1", "short", 1)
    cells = cells_of(planned.runs)[:2]
    original = tmp_path / "original"
    _source_export(engine, client, original, cells)
    assert (
        _reproduce(
            "--budget", "short", "--seeds", "1", "--restore-from", str(original), "--restore-only"
        )
        == 0
    )
    target = make_engine(f"sqlite:///{data_dir_env / 'empc.sqlite3'}")
    with read_session(target) as session:
        runs = session.query(Run).all()
        assert sorted(run.name for run in runs) == sorted(cell.name for cell in cells)
        assert {run.sweep.name for run in runs if run.sweep} == {planned.name}
    assert _reproduce("--budget", "short", "--seeds", "1", "--restore-from", str(original),
                      "--no-wait") == 0  # fmt: skip
    with read_session(target) as session:
        assert session.query(Run).filter(Run.status == "queued").count() == len(planned.runs) - 2
        assert session.query(Run).count() == len(planned.runs)  # restored twice: still once
    target.dispose()


def test_csv_text_cells_are_read_back(tmp_path: Path) -> None:
    """A quoted cell (the export's formula guard) reads back as the planned text."""
    frame = pd.DataFrame({"name": ["'-x"]})
    buffer = io.StringIO()
    frame.to_csv(buffer, index=False)
    from db.restore_export import _text

    assert _text(pd.read_csv(io.StringIO(buffer.getvalue()), dtype=str)["name"][0]) == "-x"


def test_a_cancelled_run_is_restored_cancelled_and_replanning_requeues_it(
    engine: Engine, client: TestClient, fresh: tuple[Engine, TestClient], tmp_path: Path
) -> None:
    """A grid whose export holds a cancelled run reads as partial after restoring, as it did."""
    original = tmp_path / "original"
    _source_export(engine, client, original)
    never = queue.enqueue(engine, CELLS[2].config, name=CELLS[2].name, tags=CELLS[2].tags)
    assert queue.cancel(engine, never) == queue.RunStatus.CANCELLED
    with write_session(engine) as session:
        sweep_id = session.query(Sweep).one().id
        session.execute(update(Run).where(Run.id == never).values(sweep_id=sweep_id))
    _export(client, sweep_id, original)

    selection = select_restorable(CELLS, original)
    assert [r.status for r in selection.runs] == ["succeeded", "succeeded", "cancelled"]
    assert selection.not_exported == []
    target, target_client = fresh
    plan = restore_runs(target, SWEEP, {"grid": "test"}, selection.runs)
    assert len(plan.restored) == 3
    restored = tmp_path / "restored"
    _export(target_client, plan.sweep_id, restored)
    runs_drop = [*DATABASE_COLUMNS, "error"]
    pd.testing.assert_frame_equal(
        _frame(original / "runs.csv", runs_drop, ["name"]),
        _frame(restored / "runs.csv", runs_drop, ["name"]),
    )
    with read_session(target) as session:
        cancelled = session.query(Run).filter(Run.name == CELLS[2].name).one()
        assert cancelled.status == "cancelled" and cancelled.cost is None
        assert session.query(EvaluationEpisode).filter_by(run_id=cancelled.id).count() == 0

    replanned = ensure_sweep(target, SWEEP, {"grid": "test"}, CELLS)
    assert len(replanned.requeued) == 1 and replanned.new == []
    with read_session(target) as session:
        assert session.query(Run).filter(Run.name == CELLS[2].name).one().status == "queued"


def _sweep_export(
    engine: Engine, client: TestClient, directory: Path, name: str, cells: Sequence[PlannedCell]
) -> int:
    """Finish ``cells``' runs in a new sweep ``name``; export it into ``directory``; its id."""
    ids = [_finish(engine, cell, summary=_summary(i)) for i, cell in enumerate(cells)]
    sweep_id = _into_sweep(engine, ids, name)
    _export(client, sweep_id, directory)
    return sweep_id


def _sweeps_by_name(engine: Engine) -> dict[str, list[str]]:
    with read_session(engine) as session:
        return {
            sweep.name: sorted(f"{run.name}: {run.status}" for run in sweep.runs)
            for sweep in session.query(Sweep).all()
        }


def test_rerun_plans_the_grid_again_in_its_own_sweep(
    capsys: pytest.CaptureFixture[str], data_dir_env: Path
) -> None:
    planned = plan_sweep("table1", "short", 1)
    args = ("--budget", "short", "--seeds", "1", "--no-wait")
    assert _reproduce(*args) == 0
    assert _reproduce(*args, "--rerun", "after-the-speed-ups") == 0
    assert _reproduce(*args, "--rerun", "after-the-speed-ups") == 0  # resumes: adds nothing
    target = make_engine(f"sqlite:///{data_dir_env / 'empc.sqlite3'}")
    sweeps = _sweeps_by_name(target)
    rerun = f"{planned.name}, rerun after-the-speed-ups"
    assert list(sweeps) == [planned.name, rerun]
    assert sweeps[rerun] == sweeps[planned.name]  # the same run names, each queued once
    assert len(sweeps[rerun]) == len(planned.runs)
    with read_session(target) as session:
        stored = session.query(Sweep).filter(Sweep.name == rerun).one().grid
    assert stored["rerun"] == "after-the-speed-ups" and stored["kind"] == "table-i"
    target.dispose()
    for label, message in ((" ", "give a non-empty label"), ("x" * 61, "at most 60 characters")):
        with pytest.raises(SystemExit):
            _reproduce(*args, "--rerun", label)
        assert f"argument --rerun: {message}" in capsys.readouterr().err


def test_restore_sweep_takes_one_of_two_sweeps_that_share_run_names(
    engine: Engine, client: TestClient, tmp_path: Path, data_dir_env: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    """A grid and its rerun, exported together, restore each into its own sweep: the first
    sweep's cancelled run stays cancelled (not filled by the rerun's succeeded run)."""
    planned = plan_sweep("table1", "short", 1)
    cells = cells_of(planned.runs)[:2]
    first, second, both = tmp_path / "first", tmp_path / "second", tmp_path / "both"
    first_id = _sweep_export(engine, client, first, planned.name, cells[:1])
    cancelled = queue.enqueue(engine, cells[1].config, name=cells[1].name, tags=cells[1].tags)
    queue.cancel(engine, cancelled)
    with write_session(engine) as session:
        session.execute(update(Run).where(Run.id == cancelled).values(sweep_id=first_id))
    _export(client, first_id, first)
    second_id = _sweep_export(engine, client, second, f"{planned.name}, rerun x", cells)
    both.mkdir()
    for name in ("runs.csv", "evaluation_episodes.csv"):
        frames = [pd.read_csv(d / name, dtype=str, keep_default_na=False) for d in (first, second)]
        pd.concat(frames).to_csv(both / name, index=False)

    restore = ("--budget", "short", "--seeds", "1", "--restore-from", str(both), "--restore-only")
    assert _reproduce(*restore, "--restore-sweep", str(first_id)) == 0
    assert _reproduce(*restore, "--restore-sweep", str(second_id), "--rerun", "x") == 0
    target = make_engine(f"sqlite:///{data_dir_env / 'empc.sqlite3'}")
    assert _sweeps_by_name(target) == {
        planned.name: sorted([f"{cells[0].name}: succeeded", f"{cells[1].name}: cancelled"]),
        f"{planned.name}, rerun x": sorted(f"{cell.name}: succeeded" for cell in cells),
    }
    target.dispose()
    capsys.readouterr()
    assert _reproduce(*restore, "--restore-sweep", "99") == 2
    assert "has no finished run of sweep 99" in capsys.readouterr().err
    assert _reproduce("--budget", "short", "--restore-sweep", "1") == 2
    assert "--restore-sweep: give --restore-from DIR" in capsys.readouterr().err

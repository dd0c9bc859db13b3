"""Export and import bundles (``db.bundles``, ``empc export`` / ``empc import``).

A real grid (a tiny DDQN run and an ``always`` baseline, one sweep, executed by ``empc worker``)
goes through ``empc export`` into a fresh database with ``empc import``: everything stored about
it comes back identical, checkpoint bytes included, and a second import adds nothing. Tampered
archives (a ``../`` member, a symlink, a wrong checksum, a newer schema, too large, not an archive)
are refused before anything is written. Also: migration 0006 gives every existing run and sweep
its own uuid.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import subprocess
import sys
import tarfile
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import Engine, func, select, text

from db import bundles, queue
from db.bundles import BundleError, BundleTooLarge, ExportRefused, export_bundle, import_bundle
from db.engine import make_engine, read_session, upgrade_to, upgrade_to_head
from db.models import Artifact, EpisodeMetric, EvaluationEpisode, Run, Sweep, Trace
from db.traces import decode_trace
from tests.api.conftest import claim_run, config_dict, store_finished_run, trained_run
from worker.config import RunConfig

ROOT = Path(__file__).resolve().parents[2]
CHILD_MODELS = (EpisodeMetric, EvaluationEpisode, Trace, Artifact)
# Columns whose values differ between databases by design (ids and references to ids).
ID_COLUMNS = {"id", "run_id", "sweep_id", "source_run_id"}


@dataclass
class Store:
    """A database with its data directory."""

    data_dir: Path
    url: str
    engine: Engine

    def env(self) -> dict[str, str]:
        return {
            **os.environ,
            "EMPC_DATA_DIR": str(self.data_dir),
            "EMPC_DATABASE_URL": self.url,
            "PYTHONPATH": str(ROOT),
        }


def new_store(directory: Path) -> Store:
    directory.mkdir(parents=True, exist_ok=True)
    url = f"sqlite:///{directory / 'empc.sqlite3'}"
    engine = make_engine(url)
    upgrade_to_head(engine)
    return Store(directory, url, engine)


def empc(store: Store, *argv: str) -> subprocess.CompletedProcess[str]:
    environment = store.env()
    environment.pop("EMPC_TEST_RUN_FUNCTION", None)
    return subprocess.run(
        [sys.executable, "-m", "worker.cli", *argv],
        cwd=ROOT,
        env=environment,
        capture_output=True,
        text=True,
        timeout=400,
    )


def counts(engine: Engine) -> dict[str, int]:
    with read_session(engine) as session:
        return {
            model.__tablename__: session.execute(
                select(func.count()).select_from(model)
            ).scalar_one()
            for model in (Sweep, Run, *CHILD_MODELS)
        }


def snapshot(store: Store) -> dict[str, Any]:
    """Everything stored about each run, keyed by uuid, without the database's own ids; traces
    decoded, artifacts with their file's bytes."""
    result: dict[str, Any] = {}
    with read_session(store.engine) as session:
        sweeps = {s.id: s for s in session.scalars(select(Sweep))}
        for run in session.scalars(select(Run).order_by(Run.id)):
            columns = {
                c.key: getattr(run, c.key)
                for c in Run.__mapper__.column_attrs
                if c.key not in ID_COLUMNS
            }
            sweep = sweeps.get(run.sweep_id) if run.sweep_id else None
            children: dict[str, list[Any]] = {}
            for model in CHILD_MODELS:
                rows = session.scalars(
                    select(model).where(model.run_id == run.id).order_by(model.id)
                )
                children[model.__tablename__] = [
                    {
                        c.key: getattr(row, c.key)
                        for c in model.__mapper__.column_attrs
                        if c.key not in ID_COLUMNS | {"data", "path"}
                    }
                    for row in rows
                ]
            traces = {
                (t.attempt, t.episode): decode_trace(t.data, t.fields)
                for t in session.scalars(select(Trace).where(Trace.run_id == run.id))
            }
            files = {}
            for artifact in session.scalars(select(Artifact).where(Artifact.run_id == run.id)):
                path = store.data_dir / artifact.path
                files[(artifact.attempt, artifact.kind)] = (
                    path.read_bytes() if path.is_file() else None
                )
            result[run.uuid] = {
                "columns": columns,
                "summary": run.summary,
                "sweep": (sweep.uuid, sweep.name, sweep.grid) if sweep else None,
                "children": children,
                "traces": traces,
                "files": files,
            }
    return result


def assert_same(left: dict[str, Any], right: dict[str, Any]) -> None:
    assert left.keys() == right.keys()
    for key in left:
        a, b = left[key], right[key]
        assert a["columns"] == b["columns"], key
        assert a["summary"] == b["summary"]
        assert a["sweep"] == b["sweep"]
        assert a["children"] == b["children"]
        assert a["traces"].keys() == b["traces"].keys()
        for episode, arrays in a["traces"].items():
            assert list(arrays) == list(b["traces"][episode])
            for name, values in arrays.items():
                np.testing.assert_array_equal(values, b["traces"][episode][name])
                assert values.dtype == b["traces"][episode][name].dtype
        assert a["files"] == b["files"]


def data_files(directory: Path) -> set[Path]:
    return {
        p.relative_to(directory)
        for p in directory.rglob("*")
        if p.is_file() and not p.name.startswith("empc.sqlite3")
    }


# --- a real grid, exported and imported with the CLI --------------------------------------------

TINY_DDQN = {"hidden_sizes": [16], "learning_starts": 20}


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Store, Path]]:
    """A finished sweep (tiny DDQN + always) run by ``empc worker``, and its exported bundle."""
    store = new_store(tmp_path_factory.mktemp("origin"))
    configs = [
        RunConfig(
            algorithm="ddqn",
            seed=3,
            total_steps=80,
            eval_every_episodes=2,
            scenario={"episode_duration_s": 4.0},
            hyperparameters=TINY_DDQN,
        ).model_dump(mode="json"),
        RunConfig(
            algorithm="always", seed=3, total_steps=20, scenario={"episode_duration_s": 4.0}
        ).model_dump(mode="json"),
    ]
    queue.enqueue_sweep(
        store.engine,
        "bundle grid",
        {"algorithms": ["ddqn", "always"], "seeds": [3]},
        configs,
        tags=("bundle",),
    )
    done = empc(store, "worker", "--concurrency", "2", "--exit-when-idle")
    assert done.returncode == 0, done.stderr[-3000:]
    with read_session(store.engine) as session:
        statuses = {r.algorithm: (r.status, r.error) for r in session.scalars(select(Run))}
    assert statuses == {"ddqn": ("succeeded", None), "always": ("succeeded", None)}
    bundle = store.data_dir.parent / "grid.tar.gz"
    exported = empc(store, "export", "--sweep", "1", "-o", str(bundle))
    assert exported.returncode == 0, exported.stderr
    assert json.loads(exported.stdout)["runs"] == [1, 2]
    yield store, bundle
    store.engine.dispose()


@pytest.mark.timeout(420)
def test_a_grid_round_trips_into_a_fresh_database(grid: tuple[Store, Path], tmp_path: Path) -> None:
    origin, bundle = grid
    with read_session(origin.engine) as session:
        learned = session.scalars(select(Run).where(Run.algorithm == "ddqn")).one()
        kinds = {a.kind for a in learned.artifacts}
        assert {"final", "best"} <= kinds
        assert session.scalars(select(Trace).where(Trace.run_id == learned.id)).first()
        assert session.scalars(
            select(EvaluationEpisode).where(EvaluationEpisode.run_id == learned.id)
        ).first()
    with tarfile.open(bundle) as tar:
        manifest = json.load(tar.extractfile("manifest.json"))  # type: ignore[arg-type]
    assert manifest["format"] == "empc-bundle"
    assert manifest["schema_version"] == bundles.head_revision()
    assert manifest["with_files"] is True and manifest["counts"]["runs"] == 2
    assert manifest["counts"]["files"] == len(kinds)
    assert all(len(entry["sha256"]) == 64 for entry in manifest["members"].values())

    target = new_store(tmp_path / "fresh")
    # Something already there, so that the imported ids differ from the exported ones.
    store_finished_run(target.engine, seed=11)
    store_finished_run(target.engine, seed=12)
    done = empc(target, "import", str(bundle))
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["runs_imported"] == [3, 4] and summary["runs_present"] == []
    assert summary["run_ids"] == {"1": 3, "2": 4}
    assert summary["sweeps_created"] == [1] and summary["sweeps_matched"] == []
    assert summary["files_written"] == len(kinds)

    imported = snapshot(target)
    original = snapshot(origin)
    assert_same(original, {key: imported[key] for key in original})
    with read_session(target.engine) as session:
        runs = list(session.scalars(select(Run).where(Run.id.in_([3, 4]))))
        assert {run.sweep_id for run in runs} == {1}
        for artifact in session.scalars(select(Artifact).where(Artifact.run_id.in_([3, 4]))):
            data = (target.data_dir / artifact.path).read_bytes()
            assert hashlib.sha256(data).hexdigest() == artifact.sha256
            assert len(data) == artifact.size_bytes
            assert artifact.path.startswith("artifacts/imported/")

    # Twice: nothing new, the same mapping.
    before, files_before = counts(target.engine), data_files(target.data_dir)
    again = empc(target, "import", str(bundle))
    assert again.returncode == 0, again.stderr
    second = json.loads(again.stdout)
    assert second["runs_imported"] == [] and second["runs_present"] == [3, 4]
    assert second["sweeps_created"] == [] and second["sweeps_matched"] == [1]
    assert second["run_ids"] == {"1": 3, "2": 4} and second["files_written"] == 0
    assert counts(target.engine) == before
    assert data_files(target.data_dir) == files_before
    target.engine.dispose()


def test_export_without_files_keeps_results_and_imports_artifacts_as_absent(
    grid: tuple[Store, Path], tmp_path: Path
) -> None:
    origin, full = grid
    small = tmp_path / "small.tar.gz"
    done = empc(origin, "export", "--runs", "1,2", "--without-files", "-o", str(small))
    assert done.returncode == 0, done.stderr
    assert small.stat().st_size < full.stat().st_size
    with tarfile.open(small) as tar:
        names = tar.getnames()
        manifest = json.load(tar.extractfile("manifest.json"))  # type: ignore[arg-type]
    assert not [name for name in names if name.startswith("files/")]
    assert manifest["with_files"] is False and manifest["counts"]["files"] == 0

    target = new_store(tmp_path / "fresh")
    summary = import_bundle(target.engine, small, target.data_dir)
    assert (
        summary.files_written == 0
        and summary.artifacts_without_file == manifest["counts"]["artifacts"]
    )
    imported, original = snapshot(target), snapshot(origin)
    for key, run in original.items():
        assert imported[key]["summary"] == run["summary"]
        assert imported[key]["children"] == run["children"]  # artifact rows too (size, sha256)
        assert set(imported[key]["files"].values()) <= {None}
    target.engine.dispose()


# --- small bundles from direct writes -------------------------------------------------------------


@pytest.fixture
def origin(tmp_path: Path) -> Iterator[Store]:
    store = new_store(tmp_path / "origin")
    yield store
    store.engine.dispose()


@pytest.fixture
def target(tmp_path: Path) -> Iterator[Store]:
    store = new_store(tmp_path / "target")
    yield store
    store.engine.dispose()


def export_to(store: Store, path: Path, **selection: Any) -> bundles.ExportSummary:
    buffer = io.BytesIO()
    with read_session(store.engine) as session:
        summary = export_bundle(session, buffer, store.data_dir, **selection)
    path.write_bytes(buffer.getvalue())
    return summary


@pytest.fixture
def bundle(origin: Store, tmp_path: Path) -> Path:
    """A bundle of a trained run (with two checkpoint files) and a baseline."""
    trained_run(origin.engine, origin.data_dir, seed=1)
    store_finished_run(origin.engine, seed=2)
    path = tmp_path / "bundle.tar.gz"
    export_to(origin, path, run_ids=[1, 2])
    return path


def members_of(path: Path) -> dict[str, bytes]:
    with tarfile.open(path) as tar:
        return {
            m.name: tar.extractfile(m).read()  # type: ignore[union-attr]
            for m in tar.getmembers()
            if m.isfile()
        }


def write_archive(
    path: Path,
    members: dict[str, bytes],
    *,
    extra: Callable[[tarfile.TarFile], None] | None = None,
    reseal: bool = True,
) -> Path:
    """An archive of ``members`` (manifest last); ``reseal``: the manifest's checksums made to
    match the (changed) members, so that only the change under test is wrong."""
    manifest = json.loads(members["manifest.json"])
    if reseal:
        manifest["members"] = {
            name: {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}
            for name, data in members.items()
            if name != "manifest.json"
        }
    members = {**members, "manifest.json": json.dumps(manifest).encode()}
    with tarfile.open(path, "w:gz") as tar:
        for name, data in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(data)
            tar.addfile(info, io.BytesIO(data))
        if extra is not None:
            extra(tar)
    return path


def assert_nothing_written(target: Store, files_before: set[Path]) -> None:
    assert counts(target.engine) == dict.fromkeys(counts(target.engine), 0)
    assert data_files(target.data_dir) == files_before


def test_a_member_path_with_dot_dot_writes_nothing(bundle: Path, target: Store, tmp_path: Path):
    members = members_of(bundle)
    members["files/../../escaped.txt"] = b"out"
    bad = write_archive(tmp_path / "bad.tar.gz", members)
    before = data_files(target.data_dir)
    with pytest.raises(BundleError) as raised:
        import_bundle(target.engine, bad, target.data_dir)
    assert raised.value.member == "files/../../escaped.txt"
    assert "'..'" in str(raised.value)
    assert_nothing_written(target, before)
    assert not list(tmp_path.rglob("escaped.txt"))


@pytest.mark.parametrize("name", ["/etc/passwd", "C:/x", "a\\..\\b", "files//x", "./manifest.json"])
def test_absolute_or_odd_member_paths_are_refused(name: str) -> None:
    with pytest.raises(BundleError) as raised:
        bundles.check_member_name(name)
    assert raised.value.member == name


def test_a_symlink_member_is_refused(bundle: Path, target: Store, tmp_path: Path) -> None:
    def add_link(tar: tarfile.TarFile) -> None:
        link = tarfile.TarInfo("files/link")
        link.type, link.linkname = tarfile.SYMTYPE, "../../../etc/passwd"
        tar.addfile(link)

    bad = write_archive(tmp_path / "bad.tar.gz", members_of(bundle), extra=add_link)
    before = data_files(target.data_dir)
    with pytest.raises(BundleError, match="symbolic link") as raised:
        import_bundle(target.engine, bad, target.data_dir)
    assert raised.value.member == "files/link"
    assert_nothing_written(target, before)


def test_a_wrong_checksum_writes_nothing(bundle: Path, target: Store, tmp_path: Path) -> None:
    members = members_of(bundle)
    runs = json.loads(members["runs.json"])
    runs[0]["cost"] = 0.001  # a better result than the run had
    members["runs.json"] = json.dumps(runs).encode()
    bad = write_archive(tmp_path / "bad.tar.gz", members, reseal=False)
    before = data_files(target.data_dir)
    with pytest.raises(BundleError, match="sha256 checksum mismatch") as raised:
        import_bundle(target.engine, bad, target.data_dir)
    assert raised.value.member == "runs.json"
    assert_nothing_written(target, before)
    # The CLI: exit code 2 and one line naming the member.
    done = empc(target, "import", str(bad))
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "runs.json" in lines[0] and "checksum" in lines[0]
    assert_nothing_written(target, before)


def test_a_corrupt_checkpoint_file_is_refused(bundle: Path, target: Store, tmp_path: Path) -> None:
    members = members_of(bundle)
    name = next(n for n in members if n.startswith("files/"))
    members[name] = b"weightz"
    bad = write_archive(tmp_path / "bad.tar.gz", members, reseal=False)
    with pytest.raises(BundleError, match="checksum") as raised:
        import_bundle(target.engine, bad, target.data_dir)
    assert raised.value.member == name
    assert_nothing_written(target, set())


def test_a_newer_schema_version_is_refused(bundle: Path, target: Store, tmp_path: Path) -> None:
    members = members_of(bundle)
    manifest = json.loads(members["manifest.json"])
    manifest["schema_version"] = "9999"
    members["manifest.json"] = json.dumps(manifest).encode()
    bad = write_archive(tmp_path / "bad.tar.gz", members)
    with pytest.raises(BundleError, match="newer code") as raised:
        import_bundle(target.engine, bad, target.data_dir)
    assert (raised.value.member, raised.value.field) == ("manifest.json", ["schema_version"])
    assert_nothing_written(target, set())
    # An older revision this code knows is fine.
    manifest["schema_version"] = bundles.schema_revisions()[-2]
    members["manifest.json"] = json.dumps(manifest).encode()
    good = write_archive(tmp_path / "good.tar.gz", members)
    assert import_bundle(target.engine, good, target.data_dir).runs_imported == [1, 2]


@pytest.mark.parametrize(
    ("change", "member", "field"),
    [
        (lambda m: m["runs.json"].replace(b'"succeeded"', b'"running"', 1), "runs.json", [0, "status"]),
        (lambda m: m["runs.json"].replace(b'"notes":', b'"notez":', 1), "runs.json", [0, "notez"]),
        (lambda m: m["episode_metrics.json"].replace(b'"episode":0', b'"episode":"0"', 1),
         "episode_metrics.json", [0, "episode"]),
        (lambda m: m["runs.json"].replace(b'"cost":0.21', b'"cost":NaN', 1), "runs.json", None),
    ],
)  # fmt: skip
def test_rows_that_break_the_schema_are_refused_naming_the_field(
    bundle: Path,
    target: Store,
    tmp_path: Path,
    change: Callable[[dict[str, bytes]], bytes],
    member: str,
    field: list[Any] | None,
) -> None:
    members = members_of(bundle)
    changed = change(members)
    assert changed != members[member]
    members[member] = changed
    bad = write_archive(tmp_path / "bad.tar.gz", members)
    with pytest.raises(BundleError) as raised:
        import_bundle(target.engine, bad, target.data_dir)
    assert raised.value.member == member
    if field is not None:
        assert raised.value.field == field
    assert_nothing_written(target, set())


def test_an_oversized_or_unreadable_archive_is_refused(
    bundle: Path, target: Store, tmp_path: Path
) -> None:
    with pytest.raises(BundleTooLarge):
        import_bundle(target.engine, bundle, target.data_dir, max_bytes=100)
    size = bundle.stat().st_size  # the archive fits, what it unpacks to does not
    with pytest.raises(BundleTooLarge, match="unpacks"):
        import_bundle(target.engine, bundle, target.data_dir, max_bytes=size + 1)
    garbage = tmp_path / "garbage.tar.gz"
    garbage.write_bytes(os.urandom(3000))
    with pytest.raises(BundleError, match="not a readable gzip-compressed tar archive"):
        import_bundle(target.engine, garbage, target.data_dir)
    truncated = tmp_path / "truncated.tar.gz"
    truncated.write_bytes(bundle.read_bytes()[: size // 2])
    with pytest.raises(BundleError):
        import_bundle(target.engine, truncated, target.data_dir)
    assert_nothing_written(target, set())


def test_a_failed_transaction_removes_the_files_it_wrote(
    bundle: Path, target: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(*args: Any, **kwargs: Any) -> set[str]:
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(bundles.importing, "_write_rows", broken)
    with pytest.raises(RuntimeError):
        import_bundle(target.engine, bundle, target.data_dir)
    assert_nothing_written(target, set())
    assert not list((target.data_dir / "artifacts" / "imported").iterdir())


def test_a_file_in_the_way_is_a_conflict_and_nothing_is_written(
    bundle: Path, target: Store
) -> None:
    artifacts = json.loads(members_of(bundle)["artifacts.json"])
    blocker = target.data_dir / "artifacts" / "imported" / artifacts[1]["run_uuid"] / "attempt-1"
    blocker.mkdir(parents=True)
    (blocker / "best.zip").write_bytes(b"someone else's")
    with pytest.raises(bundles.ImportConflict, match=r"best\.zip already exists"):
        import_bundle(target.engine, bundle, target.data_dir)
    assert counts(target.engine) == dict.fromkeys(counts(target.engine), 0)
    assert data_files(target.data_dir) == {blocker.relative_to(target.data_dir) / "best.zip"}
    assert (blocker / "best.zip").read_bytes() == b"someone else's"


def test_unfinished_runs_are_refused_by_name_or_skipped(origin: Store, tmp_path: Path) -> None:
    store_finished_run(origin.engine, seed=1)
    queued = queue.enqueue(origin.engine, config_dict(seed=2))
    running = queue.enqueue(origin.engine, config_dict(seed=3))
    claim_run(origin.engine, running)
    path = tmp_path / "b.tar.gz"
    with pytest.raises(ExportRefused) as raised:
        export_to(origin, path, run_ids=[1, queued, running])
    assert raised.value.runs == {queued: "queued", running: "running"}
    assert f"{queued} (queued)" in str(raised.value)
    done = empc(origin, "export", "--runs", f"1,{queued}", "-o", str(path))
    assert done.returncode == 2 and f"{queued} (queued)" in done.stderr
    assert not path.exists() and not list(tmp_path.glob("*.partial"))
    summary = export_to(origin, path, run_ids=[1, queued, running], skip_unfinished=True)
    assert summary.run_ids == [1] and summary.skipped_runs == {queued: "queued", running: "running"}
    assert json.loads(members_of(path)["manifest.json"])["skipped_runs"] == {
        str(queued): "queued",
        str(running): "running",
    }
    missing = empc(origin, "export", "--runs", "1,99", "-o", str(tmp_path / "c.tar.gz"))
    assert missing.returncode == 2 and "99" in missing.stderr


def _reevaluation(store: Store, source_id: int) -> int:
    with read_session(store.engine) as session:
        source = session.get(Run, source_id)
        assert source is not None
        checkpoints = {a.kind: a.path for a in source.artifacts}
        config = {
            **source.config,
            "reevaluation": {"source_run_id": source_id, "checkpoints": checkpoints},
        }
    run_id = queue.enqueue(store.engine, config, source_run_id=source_id, tags=("re-evaluation",))
    queue.complete(store.engine, claim_run(store.engine, run_id), {"cost": 0.3, "return": -0.3})
    return run_id


def test_a_reevaluation_keeps_its_source_when_the_source_comes_along(
    origin: Store, target: Store, tmp_path: Path
) -> None:
    store_finished_run(target.engine, seed=9)  # so that ids shift
    source = trained_run(origin.engine, origin.data_dir, seed=1)
    reevaluation = _reevaluation(origin, source)
    alone = tmp_path / "alone.tar.gz"
    export_to(origin, alone, run_ids=[reevaluation])
    both = tmp_path / "both.tar.gz"
    export_to(origin, both, run_ids=[source, reevaluation])

    # Without its source (this database does not hold it): source_run_id NULL.
    first = import_bundle(target.engine, alone, target.data_dir)
    with read_session(target.engine) as session:
        orphan = session.get(Run, first.run_ids[reevaluation])
        assert orphan is not None and orphan.source_run_id is None

    second = tmp_path / "second"
    other = new_store(second)
    summary = import_bundle(other.engine, both, other.data_dir)
    with read_session(other.engine) as session:
        new_source = summary.run_ids[source]
        run = session.get(Run, summary.run_ids[reevaluation])
        assert run is not None and run.source_run_id == new_source
        paths = {a.kind: a.path for a in session.get(Run, new_source).artifacts}  # type: ignore[union-attr]
        assert run.config["reevaluation"] == {"source_run_id": new_source, "checkpoints": paths}
        assert all((other.data_dir / path).read_bytes() == b"weights" for path in paths.values())
    other.engine.dispose()


def test_an_imported_run_joins_the_existing_sweep_of_its_uuid(
    origin: Store, target: Store, tmp_path: Path
) -> None:
    grid = {"algorithms": ["always"], "seeds": [0, 1]}
    sweep_id, run_ids = queue.enqueue_sweep(
        origin.engine, "two seeds", grid, [config_dict(seed=0), config_dict(seed=1)]
    )
    for run_id in run_ids:
        queue.complete(origin.engine, claim_run(origin.engine, run_id), {"cost": 0.1})
    first, second = tmp_path / "first.tar.gz", tmp_path / "second.tar.gz"
    export_to(origin, first, run_ids=[run_ids[0]])
    export_to(origin, second, run_ids=[run_ids[1]])
    one = import_bundle(target.engine, first, target.data_dir)
    two = import_bundle(target.engine, second, target.data_dir)
    assert one.sweeps_created == [1] and two.sweeps_matched == [1] and two.sweeps_created == []
    with read_session(target.engine) as session:
        sweep = session.get(Sweep, 1)
        assert sweep is not None and (sweep.name, sweep.grid) == ("two seeds", grid)
        assert [r.sweep_id for r in session.scalars(select(Run))] == [1, 1]
    # The whole sweep again: both runs present, nothing added.
    whole = tmp_path / "whole.tar.gz"
    export_to(origin, whole, sweep_id=sweep_id)
    three = import_bundle(target.engine, whole, target.data_dir)
    assert three.runs_imported == [] and sorted(three.runs_present) == [1, 2]
    assert counts(target.engine)["runs"] == 2


# --- migration 0006 ------------------------------------------------------------------------------


def test_migration_0006_gives_every_existing_run_and_sweep_its_own_uuid(db_url: str) -> None:
    engine = make_engine(db_url)
    try:
        upgrade_to(engine, "0005")
        with engine.begin() as connection:  # rows as code of revision 0005 writes them
            sweep_ids = [
                connection.execute(
                    text("INSERT INTO sweeps (name, grid, created_at) VALUES ('s', '{}', "
                         "'2026-01-01 00:00:00') RETURNING id")
                ).scalar_one()
                for _ in range(2)
            ]  # fmt: skip
            for number in range(5):
                connection.execute(
                    text(
                        "INSERT INTO runs (name, algorithm, config, rho_c, seed, tags, "
                        "sweep_id, status, priority, cancel_requested, progress, attempt, "
                        "max_attempts, created_at, log, stopped_early) VALUES ('old', "
                        "'always', '{}', 0.01, 0, '[]', :sweep, 'succeeded', 0, false, 1.0, 1, "
                        "3, '2026-01-01 00:00:00', '', false)"
                    ),
                    {"sweep": sweep_ids[number % 2]},
                )
        upgrade_to(engine, "head")
        with read_session(engine) as session:
            run_uuids = list(session.execute(select(Run.uuid)).scalars())
            sweep_uuids = list(session.execute(select(Sweep.uuid)).scalars())
            notes = set(session.execute(select(Run.notes)).scalars())
        for values, n in ((run_uuids, 5), (sweep_uuids, 2)):
            assert len(values) == n and len(set(values)) == n
            assert all(value and str(uuid.UUID(value)) == value for value in values)
        assert notes == {""}
        # A new row gets its own fresh one.
        new_id = queue.enqueue(engine, config_dict(seed=1))
        with read_session(engine) as session:
            new_uuid = session.get(Run, new_id).uuid  # type: ignore[union-attr]
        assert new_uuid and new_uuid not in run_uuids
    finally:
        engine.dispose()

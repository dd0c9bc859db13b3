"""Importing a bundle: ``import_bundle`` reads and validates it, then writes its files and
all rows in one transaction (the files are removed again if that fails)."""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

from sqlalchemy import (
    Engine,
    Table,
    insert,
    select,
    update,
)
from sqlalchemy import exc as sa_exc
from sqlalchemy.orm import Session

from db.bundles.format import (
    ARTIFACTS,
    CHILD_TABLES,
    COPY_CHUNK_BYTES,
    DEFAULT_MAX_BYTES,
    IMPORTED_ARTIFACTS,
    QUERY_CHUNK,
    RUNS,
    SWEEPS,
    BundleError,
    ImportConflict,
    ImportSummary,
    safe_name,
    unique_name,
)
from db.bundles.reading import Bundle, read_bundle
from db.engine import read_session, write_session


def import_bundle(
    engine: Engine, source: Path, data_dir: Path, *, max_bytes: int = DEFAULT_MAX_BYTES
) -> ImportSummary:
    """Validate the bundle at ``source`` completely, then write it: files under ``data_dir``,
    rows in one transaction. Raises ``BundleError`` (``BundleTooLarge``) and writes nothing when
    the archive is not valid; ``ImportConflict`` when a file it would write exists already.
    The archive is unpacked into a temporary directory (``TMPDIR``) first."""
    with tempfile.TemporaryDirectory(prefix="empc-import-") as staging:
        bundle = read_bundle(source, Path(staging), max_bytes=max_bytes)
        return _write_bundle(engine, bundle, data_dir)


def _existing(session: Session, table: Table, uuids: Sequence[str]) -> dict[str, int]:
    found: dict[str, int] = {}
    for start in range(0, len(uuids), QUERY_CHUNK):
        chunk = list(uuids[start : start + QUERY_CHUNK])
        query = select(table.c.uuid, table.c.id).where(table.c.uuid.in_(chunk))
        found.update({key: row_id for key, row_id in session.execute(query).all()})
    return found


def _columns_only(row: Mapping[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in row.items() if not key.startswith("_")}


def _artifact_target(row: Mapping[str, Any], used: set[str]) -> str:
    directory = IMPORTED_ARTIFACTS / row["_run_uuid"] / f"attempt-{row['attempt']}"
    name = safe_name(PurePosixPath(str(row["path"])).name, str(row["kind"]))
    return unique_name(str(directory / name), used)


def _copy_exclusive(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    with source.open("rb") as handle, target.open("xb") as out:
        shutil.copyfileobj(handle, out, COPY_CHUNK_BYTES)


def _remove(paths: Iterable[Path], data_dir: Path) -> None:
    """Remove the files, and the directories below ``artifacts/imported`` they leave empty."""
    root = (data_dir / IMPORTED_ARTIFACTS).resolve()
    for path in paths:
        with contextlib.suppress(OSError):
            path.unlink(missing_ok=True)
        parent = path.parent
        while parent.resolve() != root and root in parent.resolve().parents:
            try:
                parent.rmdir()  # only when empty
            except OSError:
                break
            parent = parent.parent


def _write_bundle(engine: Engine, bundle: Bundle, data_dir: Path) -> ImportSummary:
    rows = bundle.rows
    run_uuids = [run["uuid"] for run in rows.runs]
    with read_session(engine) as session:
        present_before = _existing(session, RUNS, run_uuids)
    new_uuids = {key for key in run_uuids if key not in present_before}
    # Where the new runs' artifact files go; written before the transaction, never over a file.
    used: set[str] = set()
    targets: dict[int, str] = {}  # index in rows.children["artifacts"] -> path
    path_map: dict[tuple[str, str], str] = {}  # (run uuid, bundle path) -> path here
    for index, artifact in enumerate(rows.children["artifacts"]):
        if artifact["_run_uuid"] in new_uuids:
            targets[index] = _artifact_target(artifact, used)
            path_map[(artifact["_run_uuid"], str(artifact["path"]))] = targets[index]
    created: dict[str, list[Path]] = {}  # run uuid -> files written
    summary = ImportSummary(schema_version=str(bundle.manifest["schema_version"]))
    try:
        for index, target in targets.items():
            artifact = rows.children["artifacts"][index]
            if artifact["_member"] is None:
                continue
            full = data_dir / target
            try:
                _copy_exclusive(bundle.members[artifact["_member"]], full)
            except FileExistsError:
                raise ImportConflict(
                    f"{target} already exists in the data directory {data_dir}: remove it (it "
                    "belongs to no stored run) and import again"
                ) from None
            created.setdefault(artifact["_run_uuid"], []).append(full)
        try:
            with write_session(engine) as session:
                late = _write_rows(session, bundle, targets, path_map, summary, new_uuids)
        except sa_exc.IntegrityError as error:
            reason = str(error.orig).splitlines()[0] if error.orig else str(error)
            raise BundleError(f"the bundle's rows break a rule of the schema ({reason})") from None
    except BaseException:
        _remove((path for paths in created.values() for path in paths), data_dir)
        raise
    # Runs another import stored meanwhile keep their own files; remove the copies made here.
    _remove((path for key in late for path in created.get(key, [])), data_dir)
    summary.files_written = sum(len(paths) for key, paths in created.items() if key not in late)
    return summary


def _write_rows(
    session: Session,
    bundle: Bundle,
    targets: Mapping[int, str],
    path_map: Mapping[tuple[str, str], str],
    summary: ImportSummary,
    planned_new: set[str],
) -> set[str]:
    """Insert the sweeps, runs and child rows that are new; returns the uuids of runs that were
    planned as new but are present now (stored by a concurrent import)."""
    rows = bundle.rows
    present = _existing(session, RUNS, [run["uuid"] for run in rows.runs])
    vanished = [run["id"] for run in rows.runs if run["uuid"] not in set(present) | planned_new]
    if vanished:
        raise ImportConflict(
            f"runs of the bundle (its ids {vanished}) were deleted here while importing: "
            "import again"
        )
    sweeps_here = _existing(session, SWEEPS, [sweep["uuid"] for sweep in rows.sweeps])
    sweep_ids: dict[str, int] = {}
    for sweep in rows.sweeps:
        if sweep["uuid"] in sweeps_here:
            sweep_ids[sweep["uuid"]] = sweeps_here[sweep["uuid"]]
            summary.sweeps_matched.append(sweeps_here[sweep["uuid"]])
        else:
            values = {key: value for key, value in sweep.items() if key != "id"}
            new_id = session.execute(insert(SWEEPS).values(**values).returning(SWEEPS.c.id))
            sweep_ids[sweep["uuid"]] = new_id.scalar_one()
            summary.sweeps_created.append(sweep_ids[sweep["uuid"]])
        summary.sweep_ids[sweep["id"]] = sweep_ids[sweep["uuid"]]

    run_ids: dict[str, int] = dict(present)
    new_runs = []
    for run in rows.runs:
        if run["uuid"] in present:
            summary.runs_present.append(present[run["uuid"]])
        else:
            values = {key: value for key, value in _columns_only(run).items() if key != "id"}
            values["sweep_id"] = sweep_ids.get(run["_sweep_uuid"]) if run["_sweep_uuid"] else None
            values["source_run_id"] = None
            inserted = session.execute(insert(RUNS).values(**values).returning(RUNS.c.id))
            run_ids[run["uuid"]] = inserted.scalar_one()
            summary.runs_imported.append(run_ids[run["uuid"]])
            new_runs.append(run)
        summary.run_ids[run["id"]] = run_ids[run["uuid"]]
    # Sources outside the bundle that this database holds (imported before, or the origin).
    outside = [
        run["_source_run_uuid"]
        for run in new_runs
        if run["_source_run_uuid"] and run["_source_run_uuid"] not in run_ids
    ]
    run_ids.update(_existing(session, RUNS, outside))
    for run in new_runs:
        _link_source(session, run, run_ids, path_map)

    new_ids = {run["uuid"]: run_ids[run["uuid"]] for run in new_runs}
    for table_name, table in zip(
        ("episode_metrics", "evaluation_episodes", "traces", "artifacts"),
        CHILD_TABLES,
        strict=True,
    ):
        batch: list[dict[str, Any]] = []
        for index, row in enumerate(rows.children[table_name]):
            owner = new_ids.get(row["_run_uuid"])
            if owner is None:
                continue
            values = {**_columns_only(row), "run_id": owner}
            if table_name == "traces":
                values["data"] = bundle.members[row["_member"]].read_bytes()
            if table_name == "artifacts":
                values["path"] = targets[index]
                if row["_member"] is None:
                    summary.artifacts_without_file += 1
            batch.append(values)
            if len(batch) >= QUERY_CHUNK:
                session.execute(insert(table), batch)
                batch = []
        if batch:
            session.execute(insert(table), batch)
    return planned_new & set(present)


def _link_source(
    session: Session,
    run: Mapping[str, Any],
    run_ids: Mapping[str, int],
    path_map: Mapping[tuple[str, str], str],
) -> None:
    """``source_run_id`` of a new run from its source's uuid (NULL when this database does not
    hold the source), and a re-evaluation config's source id and checkpoint paths to match."""
    source_uuid = run["_source_run_uuid"]
    source_id = run_ids.get(source_uuid) if source_uuid else None
    config = run["config"]
    reevaluation = config.get("reevaluation")
    values: dict[str, Any] = {"source_run_id": source_id}
    if source_id is not None and isinstance(reevaluation, dict):
        stored = {
            str(path)
            for path in session.execute(
                select(ARTIFACTS.c.path).where(ARTIFACTS.c.run_id == source_id)
            ).scalars()
        }
        checkpoints = {}
        for kind, old in dict(reevaluation.get("checkpoints") or {}).items():
            if (source_uuid, str(old)) in path_map:
                checkpoints[kind] = path_map[(source_uuid, str(old))]
            elif str(old) in stored:  # this database is where the bundle came from
                checkpoints[kind] = str(old)
            else:  # where an import of the source puts it; a missing file fails a rerun safely
                old_path = PurePosixPath(str(old))
                checkpoints[kind] = str(
                    IMPORTED_ARTIFACTS
                    / source_uuid
                    / safe_name(old_path.parent.name, "attempt")
                    / safe_name(old_path.name, str(kind))
                )
        values["config"] = {
            **config,
            "reevaluation": {
                **reevaluation,
                "source_run_id": source_id,
                "checkpoints": checkpoints,
            },
        }
    session.execute(update(RUNS).where(RUNS.c.id == run_ids[run["uuid"]]).values(**values))

"""Writing a bundle: ``export_bundle`` (finished runs, their rows and files, then the
manifest with every member's checksum)."""

from __future__ import annotations

import hashlib
import io
import json
import os
import tarfile
import time
from collections.abc import Mapping, Sequence
from pathlib import Path, PurePosixPath
from typing import IO, Any

from sqlalchemy import (
    Table,
    select,
)
from sqlalchemy.orm import Session

from db import queries
from db.bundles.format import (
    ARTIFACTS,
    BUNDLE_FORMAT,
    FORMAT_VERSION,
    MANIFEST,
    RUNS,
    SWEEPS,
    TABLE_MEMBERS,
    TRACES,
    ExportRefused,
    ExportSummary,
    dump_row,
    head_revision,
    id_chunks,
    safe_name,
    table_of,
    unique_name,
)
from db.models import (
    EpisodeMetric,
    EvaluationEpisode,
    Run,
    utc_now,
)


class _HashingReader:
    """A file object that hashes what is read from it."""

    def __init__(self, handle: IO[bytes]) -> None:
        self.handle = handle
        self.digest = hashlib.sha256()
        self.size = 0

    def read(self, size: int = -1) -> bytes:
        data = self.handle.read(size)
        self.digest.update(data)
        self.size += len(data)
        return data


class _ArchiveWriter:
    def __init__(self, destination: IO[bytes]) -> None:
        self.tar = tarfile.open(  # noqa: SIM115 (closed by close())
            fileobj=destination, mode="w:gz", compresslevel=6, format=tarfile.PAX_FORMAT
        )
        self.members: dict[str, dict[str, Any]] = {}
        self.mtime = int(time.time())

    def _info(self, name: str, size: int) -> tarfile.TarInfo:
        info = tarfile.TarInfo(name)
        info.size = size
        info.mtime = self.mtime
        info.mode = 0o644
        return info

    def add_bytes(self, name: str, data: bytes) -> None:
        self.tar.addfile(self._info(name, len(data)), io.BytesIO(data))
        self.members[name] = {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}

    def add_json(self, name: str, value: Any) -> None:
        text = json.dumps(value, allow_nan=False, ensure_ascii=False, separators=(",", ":"))
        self.add_bytes(name, text.encode("utf-8"))

    def add_file(self, name: str, path: Path) -> None:
        with path.open("rb") as handle:
            size = os.fstat(handle.fileno()).st_size
            reader = _HashingReader(handle)
            self.tar.addfile(self._info(name, size), reader)
        self.members[name] = {"sha256": reader.digest.hexdigest(), "size": size}

    def close(self) -> None:
        self.tar.close()


def _select_runs(
    session: Session, run_ids: Sequence[int] | None, sweep_id: int | None
) -> list[Run]:
    if (run_ids is None) == (sweep_id is None):
        raise ValueError("give either run_ids or sweep_id")
    if sweep_id is not None:
        queries.get_sweep(session, sweep_id)  # SweepNotFound
        run_ids = queries.sweep_run_ids(session, sweep_id)
    assert run_ids is not None
    return sorted(queries.get_runs(session, list(dict.fromkeys(run_ids))), key=lambda r: r.id)


def _file_inside(data_dir: Path, stored: str) -> Path | None:
    """The artifact's file when it exists inside the data directory, else None."""
    root = data_dir.resolve()
    path = (root / stored).resolve()
    if root not in path.parents or not path.is_file():
        return None
    return path


def export_bundle(
    session: Session,
    destination: IO[bytes],
    data_dir: Path,
    *,
    run_ids: Sequence[int] | None = None,
    sweep_id: int | None = None,
    with_files: bool = True,
    skip_unfinished: bool = False,
) -> ExportSummary:
    """Write the bundle of ``run_ids`` (or of the runs of ``sweep_id``) to ``destination``.

    Raises ``RunsNotFound`` / ``SweepNotFound`` for unknown ids and ``ExportRefused`` naming the
    runs that are not finished (unless ``skip_unfinished``: those are left out and listed in
    the manifest's ``skipped_runs``). ``with_files=False`` leaves the artifact files out (their
    rows stay, with ``member: null``); artifact files missing from the data directory are left
    out the same way and listed in ``ExportSummary.missing_files``.
    """
    runs = _select_runs(session, run_ids, sweep_id)
    unfinished = {run.id: run.status for run in runs if not run.is_finished}
    if unfinished and not skip_unfinished:
        raise ExportRefused(unfinished)
    runs = [run for run in runs if run.id not in unfinished]
    ids = [run.id for run in runs]
    missing_uuid = [run.id for run in runs if not run.uuid]
    if missing_uuid:
        raise ValueError(f"runs without a uuid: {missing_uuid} (run empc migrate)")

    run_uuid = {run.id: run.uuid for run in runs}
    run_rows = [
        dict(row)
        for chunk in id_chunks(ids)
        for row in session.execute(select(RUNS).where(RUNS.c.id.in_(chunk))).mappings()
    ]
    run_rows.sort(key=lambda row: row["id"])
    sweep_ids = sorted({row["sweep_id"] for row in run_rows if row["sweep_id"] is not None})
    if sweep_id is not None and sweep_id not in sweep_ids:
        sweep_ids.append(sweep_id)
    sweep_rows = [
        dict(row)
        for row in session.execute(select(SWEEPS).where(SWEEPS.c.id.in_(sweep_ids))).mappings()
    ]
    sweep_uuid = {row["id"]: row["uuid"] for row in sweep_rows}
    source_ids = sorted({row["source_run_id"] for row in run_rows if row["source_run_id"]})
    source_uuid = dict(
        session.execute(select(RUNS.c.id, RUNS.c.uuid).where(RUNS.c.id.in_(source_ids))).all()
    )

    archive = _ArchiveWriter(destination)
    counts: dict[str, int] = {}
    missing_files: list[str] = []
    try:
        trace_rows: list[dict[str, Any]] = []
        for chunk in id_chunks(ids):
            query = (
                select(TRACES)
                .where(TRACES.c.run_id.in_(chunk))
                .order_by(TRACES.c.run_id, TRACES.c.attempt, TRACES.c.episode)
                .execution_options(yield_per=50)
            )
            for row in session.execute(query).mappings():
                trace_member = f"traces/{len(trace_rows)}.npz"
                archive.add_bytes(trace_member, row["data"])
                trace_rows.append(
                    {
                        **dump_row(row, ("id", "run_id", "data")),
                        "run_uuid": run_uuid[row["run_id"]],
                        "member": trace_member,
                    }
                )
        artifact_rows: list[dict[str, Any]] = []
        used_names: set[str] = set()
        for chunk in id_chunks(ids):
            query = select(ARTIFACTS).where(ARTIFACTS.c.run_id.in_(chunk))
            for row in session.execute(query.order_by(ARTIFACTS.c.id)).mappings():
                member: str | None = None
                path = _file_inside(data_dir, row["path"]) if with_files else None
                if with_files and path is None:
                    missing_files.append(row["path"])
                if path is not None:
                    member = unique_name(
                        f"files/{run_uuid[row['run_id']]}/attempt-{row['attempt']}/"
                        + safe_name(PurePosixPath(row["path"]).name, row["kind"]),
                        used_names,
                    )
                    archive.add_file(member, path)
                artifact_rows.append(
                    {
                        **dump_row(row, ("id", "run_id")),
                        "run_uuid": run_uuid[row["run_id"]],
                        "member": member,
                    }
                )
        tables: dict[str, list[dict[str, Any]]] = {
            "sweeps": [dump_row(row, ()) for row in sweep_rows],
            "runs": [
                {
                    **dump_row(row, ("sweep_id", "source_run_id")),
                    "sweep_uuid": sweep_uuid.get(row["sweep_id"]),
                    "source_run_uuid": source_uuid.get(row["source_run_id"]),
                }
                for row in run_rows
            ],
            "episode_metrics": _child_rows(session, table_of(EpisodeMetric), ids, run_uuid),
            "evaluation_episodes": _child_rows(session, table_of(EvaluationEpisode), ids, run_uuid),
            "traces": trace_rows,
            "artifacts": artifact_rows,
        }
        for table, rows in tables.items():
            archive.add_json(TABLE_MEMBERS[table], rows)
            counts[table] = len(rows)
        counts["files"] = sum(1 for row in artifact_rows if row["member"])
        archive.add_json(
            MANIFEST,
            {
                "format": BUNDLE_FORMAT,
                "format_version": FORMAT_VERSION,
                "schema_version": head_revision(),
                "created_at": utc_now().isoformat(),
                "with_files": with_files,
                "counts": counts,
                "skipped_runs": {str(k): v for k, v in unfinished.items()},
                "members": archive.members,
            },
        )
    finally:
        archive.close()
    return ExportSummary(
        run_ids=ids,
        sweep_ids=sorted(sweep_uuid),
        counts=counts,
        with_files=with_files,
        skipped_runs=unfinished,
        missing_files=missing_files,
    )


def _child_rows(
    session: Session, table: Table, ids: Sequence[int], run_uuid: Mapping[int, str]
) -> list[dict[str, Any]]:
    rows = []
    for chunk in id_chunks(ids):
        query = select(table).where(table.c.run_id.in_(chunk)).order_by(table.c.id)
        for row in session.execute(query).mappings():
            rows.append({**dump_row(row, ("id", "run_id")), "run_uuid": run_uuid[row["run_id"]]})
    return rows

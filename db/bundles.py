"""Export and import bundles: finished runs with everything stored about them, in one archive.

A bundle is a gzip-compressed tar archive (``.tar.gz``) of regular files only:

- ``traces/<n>.npz``: the blob of row n of ``traces.json`` (the stored ``.npz`` bytes as they are);
- ``files/<run uuid>/attempt-<a>/<name>``: the artifact (checkpoint) files, unless the bundle was
  made ``with_files=False``;
- ``sweeps.json``, ``runs.json``, ``episode_metrics.json``, ``evaluation_episodes.json``,
  ``traces.json``, ``artifacts.json``: the rows, one JSON list per table, keyed by column name
  (times as ISO 8601 strings). Rows refer to each other by uuid, never by id: a run has
  ``sweep_uuid`` and ``source_run_uuid``, a child row ``run_uuid``; ``id`` of a run or sweep is
  the exporting database's, kept for the id mapping an import reports; an artifact row's
  ``member`` names its file (``null``: not in the bundle);
- ``manifest.json`` (the last member): ``format`` ("empc-bundle"), ``format_version``,
  ``schema_version`` (the exporting code's Alembic head revision), ``with_files``, ``counts``,
  ``skipped_runs`` and ``members``: name -> ``{"sha256", "size"}`` of every other member.

``export_bundle`` writes one; only finished runs (succeeded, failed, cancelled) are exported, a
queued or running one is refused (``ExportRefused``) unless ``skip_unfinished``. ``import_bundle``
validates the whole archive before it writes anything (``BundleError`` naming the member and
field, ``BundleTooLarge`` over the size limit), then writes the files and all rows in one
transaction (its files are removed again if that fails). Ids are remapped; a run or sweep whose
uuid the database already holds is not imported again (the run counts as present, the sweep is
matched and new runs of it join it), so importing a bundle twice adds nothing.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import os
import re
import shutil
import tarfile
import tempfile
import time
import uuid as uuid_module
import zlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath
from typing import IO, Any

from sqlalchemy import (
    JSON,
    Boolean,
    Column,
    DateTime,
    Engine,
    Float,
    Integer,
    LargeBinary,
    String,
    Table,
    Text,
    insert,
    select,
    update,
)
from sqlalchemy import exc as sa_exc
from sqlalchemy.orm import Session

from db import queries
from db.engine import MIGRATIONS_DIR, read_session, write_session
from db.errors import Conflict, StoreError
from db.models import (
    FINISHED_STATUSES,
    OUTCOMES,
    Artifact,
    Base,
    EpisodeMetric,
    EvaluationEpisode,
    Run,
    Sweep,
    Trace,
    utc_now,
)
from db.traces import InvalidTrace, decode_trace, validate_trace

BUNDLE_FORMAT = "empc-bundle"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
DEFAULT_MAX_BYTES = 2 * 2**30  # the CLI's limit (db.settings: EMPC_BUNDLE_MAX_BYTES)
# Imported artifact files go here (relative to the data directory), by run uuid and attempt.
IMPORTED_ARTIFACTS = PurePosixPath("artifacts") / "imported"
_CHUNK = 1 << 20
_QUERY_CHUNK = 500  # ids per IN (...) list
_SAFE_NAME = re.compile(r"[^A-Za-z0-9._-]")

# table -> its member
TABLE_MEMBERS: dict[str, str] = {
    "sweeps": "sweeps.json",
    "runs": "runs.json",
    "episode_metrics": "episode_metrics.json",
    "evaluation_episodes": "evaluation_episodes.json",
    "traces": "traces.json",
    "artifacts": "artifacts.json",
}


def _table(model: type[Base]) -> Table:
    table = model.__table__
    assert isinstance(table, Table)
    return table


CHILD_TABLES: tuple[Table, ...] = tuple(
    _table(model) for model in (EpisodeMetric, EvaluationEpisode, Trace, Artifact)
)
RUNS: Table = _table(Run)
SWEEPS: Table = _table(Sweep)
TRACES: Table = _table(Trace)
ARTIFACTS: Table = _table(Artifact)


# --- errors ------------------------------------------------------------------------------------


class BundleError(StoreError, ValueError):
    """The archive is not a bundle this code can import; nothing was written.

    ``member`` is the archive member at fault (None: the archive as a whole) and ``field`` the
    location inside it (list index, column name). The message names both.
    """

    def __init__(
        self, message: str, *, member: str | None = None, field: Sequence[str | int] = ()
    ) -> None:
        self.member = member
        self.field = list(field)
        where = member or ""
        for part in self.field:
            where += f"[{part}]" if isinstance(part, int) else f".{part}"
        self.reason = message
        super().__init__(f"{where}: {message}" if where else message)


class BundleTooLarge(BundleError):
    """The archive, or what it unpacks to, is larger than the size limit."""


class ExportRefused(Conflict):
    """Some of the runs to export are not finished (``runs``: id -> status)."""

    def __init__(self, runs: Mapping[int, str]) -> None:
        self.runs = dict(runs)
        listed = ", ".join(f"{run_id} ({status})" for run_id, status in self.runs.items())
        super().__init__(
            f"only finished runs can be exported; not finished: {listed} (wait for them, "
            "cancel them, or skip them)"
        )


class ImportConflict(Conflict):
    """The bundle is valid but the data directory does not allow it (a file is in the way)."""


# --- schema versions ---------------------------------------------------------------------------


def schema_revisions() -> list[str]:
    """This code's Alembic revisions, oldest first (the last is the head)."""
    from alembic.script import ScriptDirectory

    script = ScriptDirectory(str(MIGRATIONS_DIR))
    return [revision.revision for revision in reversed(list(script.walk_revisions()))]


def head_revision() -> str:
    return schema_revisions()[-1]


# --- summaries ---------------------------------------------------------------------------------


@dataclass
class ExportSummary:
    run_ids: list[int]
    sweep_ids: list[int]
    counts: dict[str, int]
    with_files: bool
    skipped_runs: dict[int, str] = field(default_factory=dict)  # id -> status
    missing_files: list[str] = field(default_factory=list)  # artifact paths without a file

    def as_dict(self) -> dict[str, Any]:
        return {
            "runs": self.run_ids,
            "sweeps": self.sweep_ids,
            "counts": self.counts,
            "with_files": self.with_files,
            "skipped_runs": {str(k): v for k, v in self.skipped_runs.items()},
            "missing_files": self.missing_files,
        }


@dataclass
class ImportSummary:
    runs_imported: list[int] = field(default_factory=list)  # new ids
    runs_present: list[int] = field(default_factory=list)  # ids of runs already stored
    sweeps_created: list[int] = field(default_factory=list)
    sweeps_matched: list[int] = field(default_factory=list)
    run_ids: dict[int, int] = field(default_factory=dict)  # bundle's id -> this database's
    sweep_ids: dict[int, int] = field(default_factory=dict)
    files_written: int = 0
    artifacts_without_file: int = 0
    schema_version: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "runs_imported": self.runs_imported,
            "runs_present": self.runs_present,
            "sweeps_created": self.sweeps_created,
            "sweeps_matched": self.sweeps_matched,
            "run_ids": {str(k): v for k, v in self.run_ids.items()},
            "sweep_ids": {str(k): v for k, v in self.sweep_ids.items()},
            "files_written": self.files_written,
            "artifacts_without_file": self.artifacts_without_file,
            "schema_version": self.schema_version,
        }


# --- rows <-> JSON -----------------------------------------------------------------------------


def _dump_value(value: Any) -> Any:
    if isinstance(value, datetime):
        return value.isoformat()
    return value


def _dump_row(row: Mapping[Any, Any], drop: Iterable[str]) -> dict[str, Any]:
    dropped = set(drop)
    return {key: _dump_value(value) for key, value in row.items() if key not in dropped}


def _chunks(values: Sequence[int]) -> Iterator[list[int]]:
    for start in range(0, len(values), _QUERY_CHUNK):
        yield list(values[start : start + _QUERY_CHUNK])


# --- export ------------------------------------------------------------------------------------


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
        for chunk in _chunks(ids)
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
        for chunk in _chunks(ids):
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
                        **_dump_row(row, ("id", "run_id", "data")),
                        "run_uuid": run_uuid[row["run_id"]],
                        "member": trace_member,
                    }
                )
        artifact_rows: list[dict[str, Any]] = []
        used_names: set[str] = set()
        for chunk in _chunks(ids):
            query = select(ARTIFACTS).where(ARTIFACTS.c.run_id.in_(chunk))
            for row in session.execute(query.order_by(ARTIFACTS.c.id)).mappings():
                member: str | None = None
                path = _file_inside(data_dir, row["path"]) if with_files else None
                if with_files and path is None:
                    missing_files.append(row["path"])
                if path is not None:
                    member = _unique(
                        f"files/{run_uuid[row['run_id']]}/attempt-{row['attempt']}/"
                        + _safe_name(PurePosixPath(row["path"]).name, row["kind"]),
                        used_names,
                    )
                    archive.add_file(member, path)
                artifact_rows.append(
                    {
                        **_dump_row(row, ("id", "run_id")),
                        "run_uuid": run_uuid[row["run_id"]],
                        "member": member,
                    }
                )
        tables: dict[str, list[dict[str, Any]]] = {
            "sweeps": [_dump_row(row, ()) for row in sweep_rows],
            "runs": [
                {
                    **_dump_row(row, ("sweep_id", "source_run_id")),
                    "sweep_uuid": sweep_uuid.get(row["sweep_id"]),
                    "source_run_uuid": source_uuid.get(row["source_run_id"]),
                }
                for row in run_rows
            ],
            "episode_metrics": _child_rows(session, _table(EpisodeMetric), ids, run_uuid),
            "evaluation_episodes": _child_rows(session, _table(EvaluationEpisode), ids, run_uuid),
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
    for chunk in _chunks(ids):
        query = select(table).where(table.c.run_id.in_(chunk)).order_by(table.c.id)
        for row in session.execute(query).mappings():
            rows.append({**_dump_row(row, ("id", "run_id")), "run_uuid": run_uuid[row["run_id"]]})
    return rows


def _safe_name(name: str, fallback: str) -> str:
    cleaned = _SAFE_NAME.sub("_", name).lstrip(".")[:100]
    return cleaned or (_SAFE_NAME.sub("_", fallback).lstrip(".")[:60] or "file") + ".bin"


def _unique(name: str, used: set[str]) -> str:
    candidate, number = name, 1
    while candidate in used:
        stem, dot, suffix = name.rpartition(".")
        candidate = f"{stem}-{number}.{suffix}" if dot and stem else f"{name}-{number}"
        number += 1
    used.add(candidate)
    return candidate


# --- reading and validating an archive ---------------------------------------------------------


def check_member_name(name: str) -> str:
    """``name`` without a trailing slash, if it is a safe relative path; else ``BundleError``."""
    if not name or "\x00" in name:
        raise BundleError("empty or NUL-containing member name", member=repr(name))
    if "\\" in name:
        raise BundleError("member name contains a backslash", member=name)
    if name.startswith("/") or re.match(r"^[A-Za-z]:", name):
        raise BundleError("absolute member path", member=name)
    parts = name.rstrip("/").split("/")
    if any(part in ("", ".", "..") for part in parts):
        raise BundleError(
            "member path is not a plain relative path (empty, '.' or '..' part)", member=name
        )
    return "/".join(parts)


@dataclass
class _Rows:
    """A bundle's rows, checked and converted to column values."""

    sweeps: list[dict[str, Any]]
    runs: list[dict[str, Any]]  # with "_sweep_uuid", "_source_run_uuid"
    children: dict[str, list[dict[str, Any]]]  # table -> rows with "_run_uuid" (and "_member")


@dataclass
class Bundle:
    """A validated bundle, unpacked into ``staging``."""

    staging: Path
    manifest: dict[str, Any]
    members: dict[str, Path]  # member -> unpacked file
    rows: _Rows


def _reject_constant(value: str) -> Any:
    raise ValueError(f"{value} is not a finite number")


def _unpack(source: Path, staging: Path, max_bytes: int) -> dict[str, tuple[Path, str, int]]:
    """Every member, unpacked into ``staging``: name -> (file, sha256, size)."""
    size = source.stat().st_size
    if size > max_bytes:
        raise BundleTooLarge(f"the archive is {size} bytes, larger than the limit of {max_bytes}")
    unpacked: dict[str, tuple[Path, str, int]] = {}
    total = 0
    try:
        with tarfile.open(source, mode="r:gz") as tar:
            for member in tar:
                name = check_member_name(member.name)
                if member.isdir():
                    continue
                if member.issym() or member.islnk():
                    kind = "symbolic" if member.issym() else "hard"
                    raise BundleError(
                        f"is a {kind} link (to {member.linkname!r}); a bundle holds regular "
                        "files only",
                        member=name,
                    )
                if not member.isreg():
                    raise BundleError("is not a regular file", member=name)
                if name in unpacked:
                    raise BundleError("appears twice in the archive", member=name)
                total += member.size
                if total > max_bytes:
                    raise BundleTooLarge(
                        f"the archive unpacks to more than the limit of {max_bytes} bytes",
                        member=name,
                    )
                target = staging / name
                if staging.resolve() not in target.resolve().parents:
                    raise BundleError("member path leaves the archive", member=name)
                target.parent.mkdir(parents=True, exist_ok=True)
                handle = tar.extractfile(member)
                assert handle is not None
                digest, written = hashlib.sha256(), 0
                with handle, target.open("xb") as out:
                    for chunk in iter(lambda: handle.read(_CHUNK), b""):  # noqa: B023
                        written += len(chunk)
                        if written > member.size:
                            raise BundleError("holds more bytes than its header says", member=name)
                        digest.update(chunk)
                        out.write(chunk)
                unpacked[name] = (target, digest.hexdigest(), written)
    except (tarfile.TarError, EOFError, zlib.error, OSError) as error:
        raise BundleError(f"not a readable gzip-compressed tar archive ({error})") from None
    return unpacked


def _load_json(path: Path, member: str) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError) as error:
        raise BundleError(f"not valid JSON ({error})", member=member) from None


def _check_manifest(manifest: Any, revisions: list[str]) -> dict[str, Any]:
    if not isinstance(manifest, dict):
        raise BundleError("expected a JSON object", member=MANIFEST)
    if manifest.get("format") != BUNDLE_FORMAT:
        raise BundleError(
            f"not an {BUNDLE_FORMAT} manifest (format {manifest.get('format')!r})",
            member=MANIFEST,
            field=["format"],
        )
    version = manifest.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version > FORMAT_VERSION:
        raise BundleError(
            f"bundle format version {version!r}: this code reads version {FORMAT_VERSION} "
            "(upgrade empc)",
            member=MANIFEST,
            field=["format_version"],
        )
    schema = manifest.get("schema_version")
    if schema not in revisions:
        raise BundleError(
            f"schema version {schema!r} is not one this code knows (its head is "
            f"{revisions[-1]}): the bundle was made by newer code; upgrade empc to import it",
            member=MANIFEST,
            field=["schema_version"],
        )
    if not isinstance(manifest.get("with_files"), bool):
        raise BundleError("expected true or false", member=MANIFEST, field=["with_files"])
    members = manifest.get("members")
    if not isinstance(members, dict):
        raise BundleError("expected an object", member=MANIFEST, field=["members"])
    for name, entry in members.items():
        if (
            not isinstance(entry, dict)
            or not isinstance(entry.get("sha256"), str)
            or not isinstance(entry.get("size"), int)
        ):
            raise BundleError(
                "expected {sha256, size}", member=MANIFEST, field=["members", str(name)]
            )
    return manifest


def _check_members(
    manifest: dict[str, Any], unpacked: Mapping[str, tuple[Path, str, int]]
) -> dict[str, Path]:
    listed: dict[str, dict[str, Any]] = manifest["members"]
    for name in unpacked:
        if name != MANIFEST and name not in listed:
            raise BundleError("is not listed in the manifest", member=name)
    for name, entry in listed.items():
        if name not in unpacked:
            raise BundleError(
                "listed in the manifest but missing from the archive", member=str(name)
            )
        _, digest, size = unpacked[name]
        if digest != entry["sha256"].lower() or size != entry["size"]:
            raise BundleError(
                f"sha256 checksum mismatch: the manifest says {entry['sha256']} "
                f"({entry['size']} bytes), the member is {digest} ({size} bytes)",
                member=name,
            )
    for table, member in TABLE_MEMBERS.items():
        if member not in listed:
            raise BundleError(f"the archive has no {table} table", member=member)
    return {name: path for name, (path, _, _) in unpacked.items() if name != MANIFEST}


def read_bundle(source: Path, staging: Path, *, max_bytes: int = DEFAULT_MAX_BYTES) -> Bundle:
    """Unpack ``source`` into ``staging`` and validate everything; ``BundleError`` if anything
    is wrong (``BundleTooLarge`` over ``max_bytes``, compressed or unpacked)."""
    unpacked = _unpack(source, staging, max_bytes)
    if MANIFEST not in unpacked:
        raise BundleError("the archive has no manifest", member=MANIFEST)
    revisions = schema_revisions()
    manifest = _check_manifest(_load_json(unpacked[MANIFEST][0], MANIFEST), revisions)
    members = _check_members(manifest, unpacked)
    tables: dict[str, list[dict[str, Any]]] = {}
    for table, member in TABLE_MEMBERS.items():
        rows = _load_json(members[member], member)
        if not isinstance(rows, list) or not all(isinstance(row, dict) for row in rows):
            raise BundleError("expected a list of objects", member=member)
        tables[table] = rows
    rows = _check_tables(tables, members)
    return Bundle(staging=staging, manifest=manifest, members=members, rows=rows)


# --- row validation ----------------------------------------------------------------------------

# Keys a table's rows carry besides its columns, and columns they never carry.
_EXTRA_KEYS: dict[str, set[str]] = {
    "sweeps": set(),
    "runs": {"sweep_uuid", "source_run_uuid"},
    "episode_metrics": {"run_uuid"},
    "evaluation_episodes": {"run_uuid"},
    "traces": {"run_uuid", "member"},
    "artifacts": {"run_uuid", "member"},
}
_NOT_CARRIED: dict[str, set[str]] = {
    "sweeps": set(),
    "runs": {"sweep_id", "source_run_id"},
    "episode_metrics": {"id", "run_id"},
    "evaluation_episodes": {"id", "run_id"},
    "traces": {"id", "run_id", "data"},
    "artifacts": {"id", "run_id"},
}
_TABLES: dict[str, Table] = {
    "sweeps": SWEEPS,
    "runs": RUNS,
    "episode_metrics": _table(EpisodeMetric),
    "evaluation_episodes": _table(EvaluationEpisode),
    "traces": TRACES,
    "artifacts": ARTIFACTS,
}
_MAX_INTEGER = 2**63 - 1


def _column_value(column: Column[Any], value: Any, member: str, where: list[str | int]) -> Any:
    def bad(expected: str) -> BundleError:
        return BundleError(f"expected {expected}, got {value!r:.80}", member=member, field=where)

    if value is None:
        if not column.nullable or column.primary_key:
            raise bad("a value")
        return None
    kind = column.type
    if isinstance(kind, Boolean):
        if not isinstance(value, bool):
            raise bad("true or false")
    elif isinstance(kind, Integer):
        if not isinstance(value, int) or isinstance(value, bool) or abs(value) > _MAX_INTEGER:
            raise bad("an integer")
    elif isinstance(kind, Float):
        if not isinstance(value, int | float) or isinstance(value, bool):
            raise bad("a number")
        if not math.isfinite(value):
            raise bad("a finite number")
        return float(value)
    elif isinstance(kind, DateTime):
        try:
            parsed = datetime.fromisoformat(value) if isinstance(value, str) else None
        except ValueError:
            parsed = None
        if parsed is None:
            raise bad("an ISO 8601 time")
        if parsed.tzinfo is not None:
            parsed = parsed.astimezone(UTC).replace(tzinfo=None)
        return parsed
    elif isinstance(kind, String | Text):
        length = getattr(kind, "length", None)
        if not isinstance(value, str):
            raise bad("a string")
        if length is not None and len(value) > length:
            raise bad(f"at most {length} characters")
    elif isinstance(kind, JSON):
        return value
    elif isinstance(kind, LargeBinary):
        raise bad("no value (binary data is a member)")
    return value


def _table_row(table_name: str, raw: dict[str, Any], index: int) -> dict[str, Any]:
    """The insertable values of a bundle row: every column checked against its type."""
    member = TABLE_MEMBERS[table_name]
    table = _TABLES[table_name]
    columns = {column.name: column for column in table.columns}
    carried = set(columns) - _NOT_CARRIED[table_name]
    for key in raw:
        if key not in carried and key not in _EXTRA_KEYS[table_name]:
            raise BundleError("unknown field", member=member, field=[index, key])
    values: dict[str, Any] = {}
    for name in carried:
        column = columns[name]
        if name not in raw:
            if (
                column.default is None
                and column.server_default is None
                and not column.nullable
                and not (column.primary_key)
            ):
                raise BundleError("missing", member=member, field=[index, name])
            continue
        values[name] = _column_value(column, raw[name], member, [index, name])
    return values


def _uuid(value: Any, member: str, where: list[str | int]) -> str:
    try:
        return str(uuid_module.UUID(str(value))) if isinstance(value, str) else ""
    except ValueError:
        pass
    raise BundleError(f"expected a uuid, got {value!r:.80}", member=member, field=where)


def _check_tables(tables: Mapping[str, list[dict[str, Any]]], members: Mapping[str, Path]) -> _Rows:
    """Every row valid, every reference resolvable, every data member used exactly once."""
    sweeps = []
    sweep_uuids: set[str] = set()
    for index, raw in enumerate(tables["sweeps"]):
        row = _table_row("sweeps", raw, index)
        key = _uuid(raw.get("uuid"), "sweeps.json", [index, "uuid"])
        if key in sweep_uuids:
            raise BundleError("appears twice", member="sweeps.json", field=[index, "uuid"])
        if not isinstance(row.get("id"), int):
            raise BundleError("missing", member="sweeps.json", field=[index, "id"])
        sweep_uuids.add(key)
        sweeps.append({**row, "uuid": key})
    runs = []
    run_uuids: set[str] = set()
    finished = {status.value for status in FINISHED_STATUSES}
    for index, raw in enumerate(tables["runs"]):
        row = _table_row("runs", raw, index)
        key = _uuid(raw.get("uuid"), "runs.json", [index, "uuid"])
        if key in run_uuids:
            raise BundleError("appears twice", member="runs.json", field=[index, "uuid"])
        if not isinstance(row.get("id"), int):
            raise BundleError("missing", member="runs.json", field=[index, "id"])
        if row.get("status") not in finished:
            raise BundleError(
                f"status {row.get('status')!r}: only finished runs are imported",
                member="runs.json",
                field=[index, "status"],
            )
        if not isinstance(row.get("config"), dict):
            raise BundleError("expected an object", member="runs.json", field=[index, "config"])
        sweep_ref = raw.get("sweep_uuid")
        if sweep_ref is not None:
            sweep_ref = _uuid(sweep_ref, "runs.json", [index, "sweep_uuid"])
            if sweep_ref not in sweep_uuids:
                raise BundleError(
                    "names a sweep the bundle does not hold",
                    member="runs.json",
                    field=[index, "sweep_uuid"],
                )
        source_ref = raw.get("source_run_uuid")
        if source_ref is not None:
            source_ref = _uuid(source_ref, "runs.json", [index, "source_run_uuid"])
        run_uuids.add(key)
        runs.append({**row, "uuid": key, "_sweep_uuid": sweep_ref, "_source_run_uuid": source_ref})
    children: dict[str, list[dict[str, Any]]] = {}
    used_members: set[str] = set()
    for table in ("episode_metrics", "evaluation_episodes", "traces", "artifacts"):
        member = TABLE_MEMBERS[table]
        rows = []
        for index, raw in enumerate(tables[table]):
            row = _table_row(table, raw, index)
            owner = _uuid(raw.get("run_uuid"), member, [index, "run_uuid"])
            if owner not in run_uuids:
                raise BundleError(
                    "names a run the bundle does not hold", member=member, field=[index, "run_uuid"]
                )
            row["_run_uuid"] = owner
            if table == "evaluation_episodes" and row.get("outcome") not in OUTCOMES:
                raise BundleError(
                    f"expected one of {', '.join(OUTCOMES)}",
                    member=member,
                    field=[index, "outcome"],
                )
            if table in ("traces", "artifacts"):
                row["_member"] = _data_member(
                    members, table, raw.get("member"), index, used_members
                )
            if table == "traces":
                _check_trace(members, row, index)
            rows.append(row)
        children[table] = rows
    unused = sorted(set(members) - set(TABLE_MEMBERS.values()) - used_members)
    if unused:
        raise BundleError("is not referred to by any row", member=unused[0])
    return _Rows(sweeps=sweeps, runs=runs, children=children)


def _data_member(
    members: Mapping[str, Path], table: str, name: Any, index: int, used: set[str]
) -> str | None:
    member = TABLE_MEMBERS[table]
    prefix = "traces/" if table == "traces" else "files/"
    if name is None and table == "artifacts":
        return None
    if not isinstance(name, str) or not name.startswith(prefix):
        raise BundleError(
            f"expected a member name under {prefix}", member=member, field=[index, "member"]
        )
    if name not in members:
        raise BundleError(
            f"names {name}, which the archive does not hold", member=member, field=[index, "member"]
        )
    if name in used:
        raise BundleError(
            f"names {name}, which another row names too", member=member, field=[index, "member"]
        )
    used.add(name)
    return name


def _check_trace(members: Mapping[str, Path], row: Mapping[str, Any], index: int) -> None:
    member = "traces.json"
    fields = row.get("fields")
    if not isinstance(fields, list) or not all(isinstance(name, str) for name in fields):
        raise BundleError("expected a list of names", member=member, field=[index, "fields"])
    try:
        arrays = decode_trace(members[row["_member"]].read_bytes(), fields)
        steps = validate_trace(arrays)
    except (InvalidTrace, KeyError, ValueError, OSError, zlib.error) as error:
        raise BundleError(
            f"not a stored trace of fields {fields} ({error})", member=row["_member"]
        ) from None
    if steps != row.get("steps"):
        raise BundleError(
            f"the trace has {steps} steps, the row says {row.get('steps')}",
            member=member,
            field=[index, "steps"],
        )


# --- import ------------------------------------------------------------------------------------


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
    for start in range(0, len(uuids), _QUERY_CHUNK):
        chunk = list(uuids[start : start + _QUERY_CHUNK])
        query = select(table.c.uuid, table.c.id).where(table.c.uuid.in_(chunk))
        found.update({key: row_id for key, row_id in session.execute(query).all()})
    return found


def _columns_only(row: Mapping[str, Any]) -> dict[str, Any]:
    return {key: value for key, value in row.items() if not key.startswith("_")}


def _artifact_target(row: Mapping[str, Any], used: set[str]) -> str:
    directory = IMPORTED_ARTIFACTS / row["_run_uuid"] / f"attempt-{row['attempt']}"
    name = _safe_name(PurePosixPath(str(row["path"])).name, str(row["kind"]))
    return _unique(str(directory / name), used)


def _copy_exclusive(source: Path, target: Path) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    with source.open("rb") as handle, target.open("xb") as out:
        shutil.copyfileobj(handle, out, _CHUNK)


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
            if len(batch) >= _QUERY_CHUNK:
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
                    / _safe_name(old_path.parent.name, "attempt")
                    / _safe_name(old_path.name, str(kind))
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

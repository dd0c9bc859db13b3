"""What a bundle is made of, shared by export, reading and import: the format's names and
version, the tables and their members, the errors, the schema revisions, the summaries, and
how rows and file names are written."""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import PurePosixPath
from typing import Any

from sqlalchemy import (
    Table,
)

from db.engine import MIGRATIONS_DIR
from db.errors import Conflict, StoreError
from db.models import (
    Artifact,
    Base,
    EpisodeMetric,
    EvaluationEpisode,
    Run,
    Sweep,
    Trace,
)

BUNDLE_FORMAT = "empc-bundle"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
DEFAULT_MAX_BYTES = 2 * 2**30  # the CLI's limit (db.settings: EMPC_BUNDLE_MAX_BYTES)
# Imported artifact files go here (relative to the data directory), by run uuid and attempt.
IMPORTED_ARTIFACTS = PurePosixPath("artifacts") / "imported"
COPY_CHUNK_BYTES = 1 << 20
QUERY_CHUNK = 500  # ids per IN (...) list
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


def table_of(model: type[Base]) -> Table:
    table = model.__table__
    assert isinstance(table, Table)
    return table


CHILD_TABLES: tuple[Table, ...] = tuple(
    table_of(model) for model in (EpisodeMetric, EvaluationEpisode, Trace, Artifact)
)
RUNS: Table = table_of(Run)
SWEEPS: Table = table_of(Sweep)
TRACES: Table = table_of(Trace)
ARTIFACTS: Table = table_of(Artifact)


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


# --- rows <-> JSON, member names ---------------------------------------------------------------


def _dump_value(value: Any) -> Any:
    if isinstance(value, datetime):
        return value.isoformat()
    return value


def dump_row(row: Mapping[Any, Any], drop: Iterable[str]) -> dict[str, Any]:
    dropped = set(drop)
    return {key: _dump_value(value) for key, value in row.items() if key not in dropped}


def id_chunks(values: Sequence[int]) -> Iterator[list[int]]:
    for start in range(0, len(values), QUERY_CHUNK):
        yield list(values[start : start + QUERY_CHUNK])


def safe_name(name: str, fallback: str) -> str:
    cleaned = _SAFE_NAME.sub("_", name).lstrip(".")[:100]
    return cleaned or (_SAFE_NAME.sub("_", fallback).lstrip(".")[:60] or "file") + ".bin"


def unique_name(name: str, used: set[str]) -> str:
    candidate, number = name, 1
    while candidate in used:
        stem, dot, suffix = name.rpartition(".")
        candidate = f"{stem}-{number}.{suffix}" if dot and stem else f"{name}-{number}"
        number += 1
    used.add(candidate)
    return candidate

"""Row validation: every row of a bundle checked against its table's columns and converted to
column values, with references by uuid resolved and trace blobs decoded (``check_tables``)."""

from __future__ import annotations

import math
import uuid as uuid_module
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    Column,
    DateTime,
    Float,
    Integer,
    LargeBinary,
    String,
    Table,
    Text,
)

from db.bundles.format import ARTIFACTS, RUNS, SWEEPS, TABLE_MEMBERS, TRACES, BundleError, table_of
from db.models import (
    FINISHED_STATUSES,
    OUTCOMES,
    EpisodeMetric,
    EvaluationEpisode,
)
from db.traces import InvalidTrace, decode_trace, validate_trace


@dataclass
class BundleRows:
    """A bundle's rows, checked and converted to column values."""

    sweeps: list[dict[str, Any]]
    runs: list[dict[str, Any]]  # with "_sweep_uuid", "_source_run_uuid"
    children: dict[str, list[dict[str, Any]]]  # table -> rows with "_run_uuid" (and "_member")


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
    "episode_metrics": table_of(EpisodeMetric),
    "evaluation_episodes": table_of(EvaluationEpisode),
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


def check_tables(
    tables: Mapping[str, list[dict[str, Any]]], members: Mapping[str, Path]
) -> BundleRows:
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
    return BundleRows(sweeps=sweeps, runs=runs, children=children)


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

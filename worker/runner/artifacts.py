"""A run's files in the data directory: artifact rows to record, checkpoints to re-evaluate."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any


def artifact_rows(paths: dict[str, str], data_dir: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """Rows for ``db.queue.finish`` (size, sha256, path relative to the data dir) and notes."""
    rows, notes = [], []
    for kind, raw_path in paths.items():
        path = Path(raw_path)
        if not path.is_file():
            notes.append(f"artifact {kind}: {raw_path} does not exist; not recorded")
            continue
        digest = hashlib.sha256()
        with path.open("rb") as handle:
            for chunk in iter(lambda: handle.read(1 << 20), b""):
                digest.update(chunk)
        try:
            stored = str(path.resolve().relative_to(data_dir.resolve()))
        except ValueError:
            stored = str(path.resolve())
        rows.append(
            {
                "kind": kind,
                "path": stored,
                "size_bytes": path.stat().st_size,
                "sha256": digest.hexdigest(),
            }
        )
    return rows, notes


class MissingCheckpoint(Exception):
    """A re-evaluation names a checkpoint file that is not (or no longer) in the data directory."""


def resolve_checkpoints(config: dict[str, Any], data_dir: Path) -> dict[str, Any]:
    """``config`` for the run's process: a re-evaluation's checkpoint paths made absolute.

    ``config["reevaluation"]["checkpoints"]`` maps kind -> path relative to ``data_dir`` (as the
    artifact rows store them); the stored config keeps those. Other configs come back as they
    are. Raises ``MissingCheckpoint`` naming the kind and path when a file is missing or lies
    outside the data directory.
    """
    source = config.get("reevaluation")
    if not source:
        return config
    root = data_dir.resolve()
    resolved: dict[str, str] = {}
    for kind, stored in dict(source.get("checkpoints") or {}).items():
        path = (root / str(stored)).resolve()
        where = (
            f"re-evaluation of run {source.get('source_run_id')}: checkpoint {kind!r} ({stored})"
        )
        if root not in path.parents:
            raise MissingCheckpoint(f"{where} lies outside the data directory {root}")
        if not path.is_file():
            raise MissingCheckpoint(
                f"{where} is missing from the data directory {root} (deleted with its run, or "
                "the worker does not share the data directory the API wrote it to)"
            )
        resolved[kind] = str(path)
    return {**config, "reevaluation": {**source, "checkpoints": resolved}}

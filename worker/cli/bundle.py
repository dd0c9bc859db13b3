"""``empc export`` and ``empc import``: finished runs as one bundle archive, and back.

``empc export (--runs 1,2,3 | --sweep ID) -o FILE [--without-files] [--skip-unfinished]`` writes
a ``.tar.gz`` bundle (``db.bundles``: the runs with every row stored about them, their sweeps,
the checkpoint files unless ``--without-files``, and a manifest with the schema version and a
sha256 of every member). ``empc import FILE`` validates the whole bundle, then writes it in one
transaction, and prints what it did as JSON (runs imported and already present, sweeps created and
matched, the id mapping). Bad input (unknown ids, unfinished runs, a corrupt or tampered archive, a
newer schema, an unsafe member path, over ``EMPC_BUNDLE_MAX_BYTES``) prints one line naming the
problem and exits with 2, having written nothing.

Both subcommands live here; ``worker.cli`` gives each its own parser (``parser.prog`` ends with
the subcommand's name) and ``args.command`` says which one runs.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from pathlib import Path

from sqlalchemy import Engine

from db.bundles import BundleError, ExportRefused, ImportConflict, export_bundle, import_bundle
from db.engine import make_engine, read_session, upgrade_to_head
from db.errors import NotFound
from db.settings import get_settings


def _run_ids(text: str) -> list[int]:
    try:
        ids = [int(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a comma list of run ids, got {text!r}"
        ) from None
    if not ids or any(run_id < 1 for run_id in ids):
        raise argparse.ArgumentTypeError(f"expected run ids >= 1, got {text!r}")
    return list(dict.fromkeys(ids))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--database-url",
        default=None,
        help="SQLAlchemy URL (default: EMPC_DATABASE_URL or the SQLite file).",
    )
    if parser.prog.split()[-1] == "export":
        which = parser.add_mutually_exclusive_group(required=True)
        which.add_argument("--runs", type=_run_ids, help="Comma list of run ids: 1,2,3.")
        which.add_argument("--sweep", type=int, help="Every run of this sweep.")
        parser.add_argument("-o", "--output", type=Path, required=True, help="Bundle to write.")
        parser.add_argument(
            "--without-files",
            action="store_true",
            help="Leave the checkpoint files out (rows and results only: small enough to commit).",
        )
        parser.add_argument(
            "--skip-unfinished",
            action="store_true",
            help="Leave queued and running runs out (with a warning) instead of refusing.",
        )
    else:
        parser.add_argument("file", type=Path, help="The bundle (.tar.gz) to import.")
        parser.add_argument(
            "--max-bytes",
            type=int,
            default=None,
            help="Largest bundle taken (default: EMPC_BUNDLE_MAX_BYTES, 2 GiB).",
        )


def main(args: argparse.Namespace) -> int:
    settings = get_settings()
    url = args.database_url or settings.resolved_database_url
    engine = make_engine(url)
    try:
        upgrade_to_head(engine)
        if args.command == "export":
            return _export(args, engine, settings.data_dir)
        return _import(args, engine, settings.data_dir, args.max_bytes or settings.bundle_max_bytes)
    finally:
        engine.dispose()


def _export(args: argparse.Namespace, engine: Engine, data_dir: Path) -> int:
    output: Path = args.output
    partial = output.with_name(output.name + ".partial")
    try:
        with read_session(engine) as session, partial.open("wb") as handle:
            summary = export_bundle(
                session,
                handle,
                data_dir,
                run_ids=args.runs,
                sweep_id=args.sweep,
                with_files=not args.without_files,
                skip_unfinished=args.skip_unfinished,
            )
        os.replace(partial, output)
    except (NotFound, ExportRefused, ValueError, OSError) as error:
        with contextlib.suppress(OSError):
            partial.unlink()
        print(f"export: {error}", file=sys.stderr)
        return 2
    for run_id, status in summary.skipped_runs.items():
        print(f"export: warning: run {run_id} is {status}: left out", file=sys.stderr)
    for path in summary.missing_files:
        print(f"export: warning: artifact file {path} is missing: left out", file=sys.stderr)
    print(json.dumps({"file": str(output), **summary.as_dict()}))
    return 0


def _import(args: argparse.Namespace, engine: Engine, data_dir: Path, max_bytes: int) -> int:
    try:
        summary = import_bundle(engine, args.file, data_dir, max_bytes=max_bytes)
    except (BundleError, ImportConflict, OSError) as error:
        print(f"import: {args.file}: {error}", file=sys.stderr)
        return 2
    print(json.dumps(summary.as_dict()))
    return 0

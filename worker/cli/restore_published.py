"""``empc restore-published``: restore the published results (``docs/results/``) into the database.

The dashboard's "Load the published results" (``POST /api/published-results``) does the same:
``db.restore_export.restore_published`` of the recipe
``worker.config.grids.published.PUBLISHED_RESULTS``, four sweeps in the export's order, each the
restore of ``empc reproduce ... --restore-from DIR --restore-sweep ID --restore-only``. Restoring
twice adds nothing. Prints one JSON line per sweep (as ``reproduce --restore-from`` does).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from db.engine import make_engine, upgrade_to_head
from db.restore_export import PlannedRestore, PublishedResultsMissing, published_results_dir
from db.restore_export import restore_published as restore
from db.settings import get_settings
from worker.cli.reproduce import restore_summary
from worker.config.grids.published import PUBLISHED_RESULTS, published_sweeps


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--from",
        dest="directory",
        type=Path,
        default=None,
        metavar="DIR",
        help="The export directory (default EMPC_PUBLISHED_RESULTS_DIR, else the repo's "
        "docs/results).",
    )
    parser.add_argument(
        "--dry-run", action="store_true", help="Count what would be restored; write nothing."
    )


def main(args: argparse.Namespace) -> int:
    settings = get_settings()
    try:
        directory = published_results_dir(args.directory or settings.published_results_dir)
    except PublishedResultsMissing as error:
        print(f"restore-published: {error}", file=sys.stderr)
        return 2
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    engine = make_engine(settings.resolved_database_url)
    upgrade_to_head(engine)

    def on_step(index: int, step: PlannedRestore) -> None:
        print(
            f"restoring sweep {index + 1} of {len(PUBLISHED_RESULTS)}: {step.name}", file=sys.stderr
        )

    try:
        results = restore(engine, directory, published_sweeps(directory), on_step, args.dry_run)
    except (OSError, ValueError, KeyError) as error:
        print(f"restore-published: {error}", file=sys.stderr)
        return 2
    for result in results:
        print(json.dumps(restore_summary(directory, result)))
    return 0

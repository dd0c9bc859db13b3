"""How long "Load the published results" takes: ``db.restore_export.restore_published`` of the
recipe (``worker.config.grids.published``) into a fresh SQLite database, then again (the
idempotent second call), repeated; medians printed with the machine.

    .venv/bin/python bench/published_restore_bench.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine import machine_info

from db.engine import make_engine, upgrade_to_head
from db.restore_export import restore_published
from db.settings import REPO_PUBLISHED_RESULTS_DIR
from worker.config.grids.published import published_sweeps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    directory = REPO_PUBLISHED_RESULTS_DIR
    first: list[float] = []
    second: list[float] = []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as folder:
            engine = make_engine(f"sqlite:///{folder}/bench.sqlite3")
            upgrade_to_head(engine)
            for times in (first, second):
                started = time.perf_counter()
                results = restore_published(engine, directory, published_sweeps(directory))
                times.append(time.perf_counter() - started)
            engine.dispose()
    restored = sum(result.already_present for result in results)
    print(f"Machine: {machine_info()}; load average {os.getloadavg()[0]:.1f}.")
    print(f"Restoring {restored} runs of {len(results)} sweeps, {args.repeats} repeats:")
    print(f"  first call (writes):  median {statistics.median(first):.2f} s  {first}")
    print(f"  second call (no-op):  median {statistics.median(second):.2f} s  {second}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

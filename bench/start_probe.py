"""Run-start latency of ``multiprocessing`` contexts, measured from a light main module.

Used by ``queue_bench.py`` as ``python bench/start_probe.py forkserver|spawn``; prints a JSON list
of seconds. It runs as its own small script because a child re-imports the parent's main module:
measuring from the (heavy) benchmark script itself would add that import to every start, which
the worker (main module ``worker.cli``, a few imports) does not pay.
"""

from __future__ import annotations

import importlib
import json
import multiprocessing
import sys
import time
from typing import Any

HEAVY_MODULES = ["worker.runner.training", "worker.empc.evaluation", "worker.empc.triggers"]
SAMPLES = 15


def report_ready(connection: Any) -> None:
    """Import what a baseline run needs (free when preloaded), then tell the parent."""
    for name in HEAVY_MODULES:
        importlib.import_module(name)
    connection.send("ready")
    connection.close()


def start_once(context: Any) -> float:
    parent, child = context.Pipe()
    started = time.perf_counter()
    process = context.Process(target=report_ready, args=(child,))
    process.start()
    child.close()
    parent.recv()
    elapsed = time.perf_counter() - started
    process.join()
    return elapsed


def measure(method: str, samples: int = SAMPLES) -> list[float]:
    context: Any = multiprocessing.get_context(method)
    if method == "forkserver":
        context.set_forkserver_preload(["start_probe", *HEAVY_MODULES])
        start_once(context)  # the fork server's own start and preload, as a worker does at start
    return [start_once(context) for _ in range(samples)]


if __name__ == "__main__":
    print(json.dumps(measure(sys.argv[1])))

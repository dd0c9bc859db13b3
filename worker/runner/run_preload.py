"""Imported once by the worker's fork server: the heavy modules every run would import anyway.

Each run's process is forked from the fork server, so it starts with casadi, torch and the
environment already loaded (about 1-2 s saved per run). A module that fails to import here is only
reported: the run that needs it then fails with the real error in its own process.
"""

from __future__ import annotations

import importlib
import sys


def _modules() -> list[str]:
    from db.settings import Settings

    return list(Settings().worker_preload_modules)


def preload() -> list[str]:
    loaded = []
    for name in ["worker.runner.run_process", *_modules()]:
        try:
            importlib.import_module(name)
            loaded.append(name)
        except Exception as error:  # never let a broken module kill the fork server
            print(f"empc worker: preload of {name} failed: {error}", file=sys.stderr)
    return loaded


PRELOADED = preload()

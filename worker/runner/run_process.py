"""The body of a run's child process: rebuild the RunConfig, call ``train``, report the result.

Runs in a process forked from the worker's fork server, so a crash, an out-of-memory kill or a
hang of one run never takes the worker down. A watcher thread reads the worker's commands; when
the worker goes away (killed with -9 or crashed) the pipe closes and the child exits at once, so
an orphaned run never keeps computing.
"""

from __future__ import annotations

import importlib
import logging
import os
import signal
import threading
import traceback
from collections.abc import Callable, Mapping
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from worker.runner.db_sink import STOP, PipeSink

DEFAULT_RUN_FUNCTION = "worker.runner.training:train"
# Test-only hook: "module:function" with train()'s signature, run instead of
# worker.runner.training.train. Guarded so that it cannot run other code by accident: only a
# module of the project's test suite (TEST_RUN_FUNCTION_PACKAGE, which no installed package
# ships: pyproject packages only worker, db and backend) is honoured; anything else refuses to
# start the worker.
TEST_RUN_FUNCTION_ENV = "EMPC_TEST_RUN_FUNCTION"
TEST_RUN_FUNCTION_PACKAGE = "tests"
ORPHAN_EXIT_CODE = 75  # the worker went away
log = logging.getLogger("empc.worker")


class TestRunFunctionRefused(ValueError):
    """``EMPC_TEST_RUN_FUNCTION`` names something other than a test suite's function."""

    __test__ = False  # not a test class, for pytest


def run_function_from_environment(environ: Mapping[str, str] | None = None) -> str:
    """The run function a worker runs: ``DEFAULT_RUN_FUNCTION``, or the test hook's
    ``tests.<module>:<function>`` (logged as TEST ONLY); raises ``TestRunFunctionRefused`` when
    the hook names a module outside the test suite."""
    source = os.environ if environ is None else environ
    hook = source.get(TEST_RUN_FUNCTION_ENV, "")
    if not hook:
        return DEFAULT_RUN_FUNCTION
    module_name = hook.partition(":")[0]
    if module_name.split(".")[0] != TEST_RUN_FUNCTION_PACKAGE:
        raise TestRunFunctionRefused(
            f"{TEST_RUN_FUNCTION_ENV}={hook!r}: the test hook only runs a function of the "
            f"project's test suite ('{TEST_RUN_FUNCTION_PACKAGE}.<module>:<function>'); "
            "unset it to run the real training"
        )
    log.warning(
        "%s=%s: TEST ONLY, runs do not execute %s",
        TEST_RUN_FUNCTION_ENV,
        hook,
        DEFAULT_RUN_FUNCTION,
    )
    return hook


def resolve_run_function(path: str) -> Callable[..., Any]:
    module_name, _, function_name = path.partition(":")
    if not module_name or not function_name:
        raise ValueError(f"run function {path!r}: expected 'module:function'")
    function: Callable[..., Any] = getattr(importlib.import_module(module_name), function_name)
    return function


def _watch_worker(connection: Connection, stop_requested: threading.Event) -> None:
    while True:
        try:
            message = connection.recv()
        except (EOFError, OSError):
            os._exit(ORPHAN_EXIT_CODE)
        if message == STOP:
            stop_requested.set()


def lower_cpu_priority(niceness: int) -> int:
    """Raise this process's niceness to ``niceness`` (never lower it: that needs privileges and
    would undo a ``nice`` the worker was started under); the niceness it then has."""
    current = os.nice(0)
    return os.nice(niceness - current) if niceness > current else current


def run_child(
    connection: Connection,
    config: dict[str, Any],
    output_dir: str,
    run_function: str,
    niceness: int = 0,
) -> None:
    """Entry point of the child process (its target); ``niceness``: its CPU priority
    (``Settings.worker_run_nice``)."""
    lower_cpu_priority(niceness)
    # Ctrl-C and a service manager's SIGTERM reach the whole process group: the worker decides
    # what happens to its runs (it asks them to stop, then kills them after a grace period).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    stop_requested = threading.Event()
    threading.Thread(
        target=_watch_worker, args=(connection, stop_requested), name="worker-watch", daemon=True
    ).start()
    sink = PipeSink(connection, stop_requested)
    try:
        from worker.config import RunConfig

        run_config = RunConfig.model_validate(config)
        train = resolve_run_function(run_function)
        Path(output_dir).mkdir(parents=True, exist_ok=True)
        result = train(run_config, sink, output_dir=Path(output_dir))
        sink.send_result(
            result.summary,
            result.artifacts,
            result.stopped_early,
            result.evaluation,
            result.evaluation_episodes,
        )
    except BaseException as error:  # report everything, including SystemExit from a library
        frames = traceback.format_exception(error)
        message = f"{type(error).__name__}: {error}\n\n" + "".join(frames)[-8000:]
        try:
            sink.send_error(message)
        except (OSError, EOFError):
            os._exit(ORPHAN_EXIT_CODE)
    finally:
        connection.close()

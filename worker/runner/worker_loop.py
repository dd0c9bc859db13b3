"""``empc worker``'s loop: claim queued runs and execute each in its own child process.

One worker process runs up to ``--concurrency`` runs at a time (``RunExecutor``, the unit that
executes one claimed run, shared with the Ray task). Around its slots the loop:

- claims runs while it has free slots (``worker.runner.claims``), and sweeps runs with expired
  leases every ``worker_sweep_interval_s``: every worker does, so a dead worker's runs come back;
- on SIGTERM / SIGINT stops claiming, asks running runs to stop, lets them finish for
  ``worker_shutdown_grace_s``, then kills the rest and requeues them (a second signal: at once).

``run_ids`` restricts a worker to given runs (``empc evaluate`` runs one re-evaluation
in-process that way). The command line is ``worker.cli.worker``.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import time
import uuid
from collections.abc import Iterable
from types import FrameType
from typing import Any

from sqlalchemy import Engine

from db.settings import Settings
from worker.runner.claims import Claimer
from worker.runner.execution import RunExecutor
from worker.runner.outcome import StopReason
from worker.runner.provenance import environment_info
from worker.runner.run_process import DEFAULT_RUN_FUNCTION

log = logging.getLogger("empc.worker")


class Worker(RunExecutor):
    """Claims queued runs and executes them, ``concurrency`` at a time, until stopped."""

    def __init__(
        self,
        engine: Engine,
        settings: Settings,
        *,
        concurrency: int = 1,
        worker_id: str | None = None,
        run_function: str = DEFAULT_RUN_FUNCTION,
        exit_when_idle: bool = False,
        run_ids: Iterable[int] | None = None,
        environment: dict[str, Any] | None = None,
    ) -> None:
        """``run_ids``: claim only these runs (each once, oldest first); an id that is not
        queued when the worker tries it is dropped. With ``exit_when_idle`` the worker then
        exits once none of them is left to claim and its runs have finished. ``environment``:
        what claims record (default ``environment_info()``, computed here)."""
        if concurrency < 1:
            raise ValueError("--concurrency: must be >= 1")
        super().__init__(engine, settings, run_function=run_function)
        self.concurrency = concurrency
        self.worker_id = worker_id or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self.exit_when_idle = exit_when_idle
        self.shutting_down = False
        self.shutdown_signals = 0
        self.claimer = Claimer(
            engine,
            settings,
            self.worker_id,
            environment=environment if environment is not None else environment_info(),
            run_ids=run_ids,
        )

    # --- signals --------------------------------------------------------------------------

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.request_shutdown()

    def request_shutdown(self) -> None:
        """Stop claiming and wind down (async-signal-safe: only flags and a pipe byte)."""
        self.shutting_down = True
        self.shutdown_signals += 1
        self._wake_up()

    # --- main loop ------------------------------------------------------------------------

    def run(self) -> int:
        log.info(
            "worker %s: concurrency %d, run function %s",
            self.worker_id,
            self.concurrency,
            self.run_function,
        )
        handled_signals = 0
        self._warm_up_fork_server()
        try:
            while True:
                if self.shutdown_signals != handled_signals:
                    handled_signals = self.shutdown_signals
                    self._begin_shutdown(immediate=handled_signals > 1)
                if not self.shutting_down:
                    self._sweep_if_due()
                    self._claim_if_free()
                if not self.slots and (
                    self.shutting_down or (self.exit_when_idle and self.claimer.queue_empty)
                ):
                    break
                self._step()
        finally:
            self._close()
        log.info("worker %s: stopped after %d runs", self.worker_id, self.runs_finished)
        return 0

    def _loop_deadlines(self, now: float) -> list[float]:
        if self.shutting_down or len(self.slots) >= self.concurrency:
            return []
        return self.claimer.deadlines(now)

    def _slot_freed(self) -> None:
        self.claimer.claim_now()

    # --- claiming and sweeping ------------------------------------------------------------

    def _sweep_if_due(self) -> None:
        held = [(slot.lease.run_id, slot.lease.attempt) for slot in self.slots]
        if self.claimer.sweep_if_due(held):
            self.studies.sweep()

    def _claim_if_free(self) -> None:
        self.claimer.claim_while(
            lambda: len(self.slots) < self.concurrency,
            lambda lease: self._start(lease, claimed_at=time.monotonic()),
        )

    # --- shutdown -------------------------------------------------------------------------

    def _begin_shutdown(self, *, immediate: bool) -> None:
        grace = 0.0 if immediate else self.settings.worker_shutdown_grace_s
        log.info(
            "worker %s: shutting down (%d running, grace %.1f s)",
            self.worker_id,
            len(self.slots),
            grace,
        )
        for slot in self.slots:
            if slot.stop_reason is None or immediate:
                reason = slot.stop_reason or StopReason.SHUTDOWN
                self._ask_to_stop(slot, reason, grace)

"""Execute one claimed run to its end: the unit both the worker loop and the Ray task run.

``RunExecutor`` owns what happens to a run once it holds a lease (``db.queue.Lease``): the run's
child process (forked from a fork server that has the heavy modules imported once,
``worker.runner.run_preload``, its body ``worker.runner.run_process.run_child``), its records
received over a pipe and written in batches (``RunRecorder``, which also extends the lease), its
cancel requests, time limit, hyperparameter-study hooks and the fenced outcome
(``worker.runner.outcome.decide_outcome``). It does all database work in one single-threaded
loop:

- on a lost lease (the run was requeued, claimed again, deleted) it kills that child and writes
  nothing more; on a cancel request seen at a write it asks the child to stop, and kills it after
  ``worker_cancel_grace_s``;
- a child that crashes, is OOM-killed or whose metrics are NaN ends its run ``failed`` with a
  readable error.

A re-evaluation (``config.reevaluation``) names the checkpoints it scores relative to the data
directory; the child is handed a config with them resolved, and the run fails without starting
when one is missing.

``RunExecutor.execute`` runs one run claimed elsewhere (the Ray task,
``worker.runner.ray_dispatcher``); ``worker.runner.worker_loop.Worker`` adds claiming, sweeping
and shutdown around the same slots.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import multiprocessing.connection
import os
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any, assert_never

from sqlalchemy import Engine
from sqlalchemy.exc import IntegrityError, SQLAlchemyError

from db.queue import (
    Lease,
    LeaseLost,
    MetricBatch,
    NonFiniteMetric,
    RunStatus,
    complete,
    fail,
    finish,
    release,
)
from db.settings import Settings
from worker.runner.artifacts import MissingCheckpoint, artifact_rows, resolve_checkpoints
from worker.runner.db_sink import STOP, EvaluationMessage, RunRecorder
from worker.runner.outcome import (
    Abandoned,
    Cancelled,
    Completed,
    Failed,
    Outcome,
    Released,
    StopReason,
    decide_outcome,
)
from worker.runner.run_process import DEFAULT_RUN_FUNCTION, run_child
from worker.runner.study_hooks import StudyHooks

log = logging.getLogger("empc.worker")

REAP_TIMEOUT_S = 5.0  # after SIGKILL, how long to wait for the child to be gone
DB_RETRY_DELAY_S = 1.0  # after a database error, wait this long before the next try


@dataclass
class RunSlot:
    """One run being executed: its lease, child process, pipe and record buffer."""

    lease: Lease
    process: BaseProcess
    connection: Connection
    recorder: RunRecorder
    next_write_at: float
    stop_reason: StopReason | None = None
    kill_at: float | None = None
    lease_lost: bool = False
    connection_open: bool = True
    finalize_after: float = 0.0
    started_monotonic: float = field(default_factory=time.monotonic)
    time_limit_s: float | None = None  # from its config's max_wall_time_s or the worker default


class RunExecutor:
    """Runs claimed runs to their end, each in its own child process (``slots``)."""

    def __init__(
        self, engine: Engine, settings: Settings, *, run_function: str = DEFAULT_RUN_FUNCTION
    ) -> None:
        self.engine = engine
        self.settings = settings
        self.run_function = run_function
        self.slots: list[RunSlot] = []
        self.context = multiprocessing.get_context("forkserver")
        self.context.set_forkserver_preload(["worker.runner.run_preload"])
        self._wakeup_read, self._wakeup_write = os.pipe()
        os.set_blocking(self._wakeup_read, False)
        os.set_blocking(self._wakeup_write, False)
        self.runs_finished = 0
        self.studies = StudyHooks(engine)  # hyperparameter studies: pruning, ask and tell
        self.cancel_requested = False  # execute(): the run is to stop as cancelled
        self.last_outcome = ""  # how the last finished run ended (for the log)

    def request_cancel(self) -> None:
        """``execute``: stop the run as cancelled (async-signal-safe: a flag and a pipe byte)."""
        self.cancel_requested = True
        self._wake_up()

    def _wake_up(self) -> None:
        """End the loop's current wait at once (async-signal-safe: one pipe byte)."""
        with contextlib.suppress(OSError):  # a full pipe already wakes the loop
            os.write(self._wakeup_write, b"x")

    # --- one claimed run ------------------------------------------------------------------

    def execute(self, lease: Lease, *, warm_up: bool = True) -> str:
        """Run one run claimed elsewhere (``lease``) to its end: its process, heartbeats, cancel
        requests, time limit and fenced outcome, exactly as a claimed run; no claiming and no
        sweeping. ``request_cancel`` (the Ray task's SIGINT handler: ``ray.cancel``) stops it
        as cancelled. ``warm_up=False``: this process's fork server already runs. Returns how
        it ended, as the log says it."""
        self.last_outcome = "lease lost"
        if warm_up:
            self._warm_up_fork_server()
        self._start(lease, claimed_at=time.monotonic())
        if not self.slots:
            return "failed before it started"
        cancelling = False
        try:
            while self.slots:
                if self.cancel_requested and not cancelling:
                    cancelling = True
                    for slot in self.slots:
                        if slot.stop_reason is None:
                            log.info("run %d: cancelled by its executor", slot.lease.run_id)
                            self._ask_to_stop(
                                slot, StopReason.CANCEL, self.settings.worker_cancel_grace_s
                            )
                self._step()
        finally:
            self._close()
        return self.last_outcome

    def _step(self) -> None:
        """Wait for a child's message, an exit or a deadline; then serve every run."""
        self._wait()
        for slot in list(self.slots):
            self._service(slot)

    def _close(self) -> None:
        self._kill_all()
        os.close(self._wakeup_read)
        os.close(self._wakeup_write)

    def _warm_up_fork_server(self) -> None:
        """Start the fork server and wait for its preloads before holding any lease.

        The fork server imports the heavy modules before it serves its first fork; without this,
        the first run's start would wait for those imports while its lease runs down.
        """
        started = time.monotonic()
        probe = self.context.Process(target=_fork_server_probe, name="empc-fork-server-probe")
        probe.start()
        probe.join()
        probe.close()
        log.info("fork server ready in %.2f s", time.monotonic() - started)

    def _wait(self) -> None:
        now = time.monotonic()
        deadlines = [self.settings.worker_poll_interval_s + now]
        for slot in self.slots:
            deadlines.append(slot.next_write_at)
            if slot.kill_at is not None:
                deadlines.append(slot.kill_at)
            if slot.finalize_after > now:
                deadlines.append(slot.finalize_after)
        deadlines.extend(self._loop_deadlines(now))
        timeout = max(0.0, min(deadlines) - now)
        waitables: list[Any] = [self._wakeup_read]
        for slot in self.slots:
            if slot.finalize_after <= now:  # an exited child's sentinel stays ready: no spinning
                waitables.append(slot.process.sentinel)
            if slot.connection_open:
                waitables.append(slot.connection)
        multiprocessing.connection.wait(waitables, timeout=timeout)
        try:
            while os.read(self._wakeup_read, 64):
                pass
        except BlockingIOError:
            pass

    def _loop_deadlines(self, now: float) -> list[float]:
        """When the loop around the slots next wants to act (claim, sweep); none here."""
        return []

    def _slot_freed(self) -> None:
        """A run has ended and its slot is free (the worker loop then claims at once)."""

    def _start(self, lease: Lease, claimed_at: float) -> None:
        output_dir = (
            self.settings.artifacts_dir / f"run-{lease.run_id}" / f"attempt-{lease.attempt}"
        )
        try:
            config = resolve_checkpoints(lease.config, self.settings.data_dir)
        except MissingCheckpoint as error:
            log.error("run %d: %s", lease.run_id, error)
            with contextlib.suppress(LeaseLost, SQLAlchemyError):  # else its lease expires
                fail(self.engine, lease, str(error))
            self.runs_finished += 1
            return
        parent_end, child_end = self.context.Pipe(duplex=True)
        process = self.context.Process(
            target=run_child,
            args=(
                child_end,
                config,
                str(output_dir.resolve()),
                self.run_function,
                self.settings.worker_run_nice,
            ),
            name=f"empc-run-{lease.run_id}-{lease.attempt}",
        )
        recorder = RunRecorder(self.engine, lease, self.settings.worker_lease_s)
        try:
            process.start()
        except Exception as error:
            log.exception("run %d: could not start its process", lease.run_id)
            with contextlib.suppress(LeaseLost, SQLAlchemyError):  # else its lease expires
                fail(self.engine, lease, f"could not start the run's process: {error}")
            parent_end.close()
            return
        finally:
            child_end.close()
        log.info("run %d attempt %d: started (pid %s)", lease.run_id, lease.attempt, process.pid)
        # The first heartbeat is due one interval after the claim (at once if starting the
        # process took that long on a busy machine).
        first_write_at = claimed_at + self.settings.worker_heartbeat_interval_s
        limit = lease.config.get("max_wall_time_s") or self.settings.worker_run_time_limit_s
        self.slots.append(
            RunSlot(
                lease,
                process,
                parent_end,
                recorder,
                next_write_at=first_write_at,
                time_limit_s=float(limit) if limit else None,
            )
        )

    # --- serving a run --------------------------------------------------------------------

    def _service(self, slot: RunSlot) -> None:
        self._drain(slot)
        now = time.monotonic()
        if (
            slot.time_limit_s is not None
            and now - slot.started_monotonic > slot.time_limit_s
            and slot.recorder.failure is None
            and slot.process.is_alive()
        ):
            # A hung run keeps heartbeating through its worker, so nothing else would end it.
            slot.recorder.fail(
                f"time limit: the run was still going after {slot.time_limit_s:g} s "
                "(max_wall_time_s / EMPC_WORKER_RUN_TIME_LIMIT_S)"
            )
        if slot.recorder.failure is not None and slot.stop_reason != StopReason.FAILURE:
            # NaN guard tripped: the run is over, no point letting it compute further.
            slot.stop_reason = StopReason.FAILURE
            slot.process.kill()
        if not slot.process.is_alive():
            self._drain(slot)  # whatever it sent just before exiting
            if now >= slot.finalize_after:
                self._finalize(slot)
            return
        if slot.lease_lost:
            return
        if slot.recorder.should_flush_now() or now >= slot.next_write_at:
            self._write(slot)
        if slot.kill_at is not None and time.monotonic() >= slot.kill_at:
            log.warning(
                "run %d: did not stop within its grace period; killing it", slot.lease.run_id
            )
            slot.process.kill()
            slot.kill_at = None

    def _drain(self, slot: RunSlot) -> None:
        if not slot.connection_open:
            return
        try:
            while slot.connection.poll(0):
                message = slot.connection.recv()
                had_pending = slot.recorder.has_pending()
                slot.recorder.add(message)
                if isinstance(message, EvaluationMessage):
                    self._report_to_study(slot, message)
                if not had_pending and slot.recorder.has_pending():
                    slot.next_write_at = min(
                        slot.next_write_at, time.monotonic() + self.settings.worker_flush_interval_s
                    )
        except (EOFError, OSError):
            slot.connection_open = False

    def _write(self, slot: RunSlot) -> None:
        try:
            result = slot.recorder.flush()
        except LeaseLost as error:
            log.warning("%s; stopping its process", error)
            self._lose_lease(slot)
            return
        except NonFiniteMetric as error:
            slot.recorder.fail(f"NaN guard: {error}")
            return
        except IntegrityError as error:
            slot.recorder.fail(
                f"could not store the run's records: {error.orig}", refuse_records=True
            )
            return
        except SQLAlchemyError as error:
            log.error("run %d: write failed (will retry): %s", slot.lease.run_id, error)
            slot.next_write_at = time.monotonic() + DB_RETRY_DELAY_S
            return
        slot.next_write_at = time.monotonic() + self.settings.worker_heartbeat_interval_s
        if result.cancel_requested and slot.stop_reason is None:
            log.info("run %d: cancel requested", slot.lease.run_id)
            self._ask_to_stop(slot, StopReason.CANCEL, self.settings.worker_cancel_grace_s)

    def _report_to_study(self, slot: RunSlot, message: EvaluationMessage) -> None:
        """A study run's periodic evaluation goes to its trial; a pruned one stops early and
        completes with what it reports (no kill deadline: its final evaluation runs)."""
        if slot.stop_reason is not None or slot.recorder.failure is not None:
            return
        if self.studies.evaluation(slot.lease.run_id, message.record):
            log.info("run %d: pruned by its study; stopping it early", slot.lease.run_id)
            self._ask_to_stop(slot, StopReason.PRUNE, 0.0)
            slot.kill_at = None

    def _ask_to_stop(self, slot: RunSlot, reason: StopReason, grace_s: float) -> None:
        slot.stop_reason = reason
        slot.kill_at = time.monotonic() + grace_s
        with contextlib.suppress(OSError, EOFError):  # already gone: nothing to stop
            slot.connection.send(STOP)

    def _lose_lease(self, slot: RunSlot) -> None:
        slot.lease_lost = True
        slot.process.kill()

    def _finalize(self, slot: RunSlot) -> None:
        """The child has exited: write the run's outcome (fenced) and free the slot."""
        slot.process.join(REAP_TIMEOUT_S)
        lease, recorder = slot.lease, slot.recorder
        outcome = decide_outcome(
            recorder.report(),
            stop_reason=slot.stop_reason,
            exitcode=slot.process.exitcode,
            lease_lost=slot.lease_lost,
        )
        written = "lease lost"
        if not isinstance(outcome, Abandoned):
            batch = recorder.take_batch()  # each outcome is one transaction: all of it or nothing
            try:
                written = self._write_outcome(lease, outcome, batch)
            except LeaseLost as error:
                log.warning("%s", error)
            except IntegrityError as error:
                # Records the schema refuses (e.g. an episode index reported twice): not
                # transient, so the run fails instead of retrying the same write forever.
                recorder.fail(
                    f"could not store the run's records: {error.orig}", refuse_records=True
                )
                slot.finalize_after = time.monotonic()
                return
            except SQLAlchemyError as error:
                log.error("run %d: final write failed (will retry): %s", lease.run_id, error)
                recorder.restore(batch)
                slot.finalize_after = time.monotonic() + DB_RETRY_DELAY_S
                return
        log.info(
            "run %d attempt %d: %s (%.2f s)",
            lease.run_id,
            lease.attempt,
            written,
            time.monotonic() - slot.started_monotonic,
        )
        self.last_outcome = written
        slot.connection.close()
        slot.process.close()
        self.slots.remove(slot)
        self.runs_finished += 1
        self._slot_freed()
        del recorder
        self.studies.run_finished(lease.run_id)  # a study's trial may be told, the next asked

    def _write_outcome(self, lease: Lease, outcome: Outcome, batch: MetricBatch) -> str:
        """Write ``outcome`` with the attempt's last records; what happened, for the log."""
        if isinstance(outcome, Failed):
            return self._fail(lease, outcome.error, batch if outcome.keep_records else None)
        if isinstance(outcome, Cancelled):
            stopped = outcome.result
            try:
                finish(
                    self.engine,
                    lease,
                    RunStatus.CANCELLED,
                    summary=stopped.summary if stopped else None,
                    batch=batch,
                    stopped_early=True,
                    evaluation=stopped.evaluation if stopped else None,
                    evaluation_episodes=stopped.evaluation_episodes if stopped else (),
                )
            except NonFiniteMetric:
                finish(self.engine, lease, RunStatus.CANCELLED, stopped_early=True)
            return "cancelled"
        if isinstance(outcome, Released):
            status = release(self.engine, lease, outcome.reason, batch=batch)
            return f"released ({status.value})"
        if isinstance(outcome, Completed):
            result = outcome.result
            artifacts, notes = artifact_rows(result.artifacts, self.settings.data_dir)
            batch.log_lines.extend(notes)
            try:
                complete(
                    self.engine,
                    lease,
                    result.summary,
                    artifacts=artifacts,
                    batch=batch,
                    stopped_early=result.stopped_early,
                    evaluation=result.evaluation,
                    evaluation_episodes=result.evaluation_episodes,
                )
            except NonFiniteMetric as error:
                return self._fail(lease, f"NaN guard: {error}", None)
            return "succeeded"
        if isinstance(outcome, Abandoned):
            raise ValueError("an abandoned attempt writes nothing")
        assert_never(outcome)

    def _fail(self, lease: Lease, error: str, batch: MetricBatch | None) -> str:
        try:
            fail(self.engine, lease, error, batch=batch)
        except NonFiniteMetric as bad:
            fail(self.engine, lease, f"{error}\n(and a metric could not be stored: {bad})")
        return "failed: " + error.splitlines()[0]

    def _kill_all(self) -> None:
        """Last resort on the way out (also after an unexpected error): no orphaned runs."""
        for slot in self.slots:
            if slot.process.is_alive():
                slot.process.kill()
            slot.process.join(REAP_TIMEOUT_S)


def _fork_server_probe() -> None:
    """Target of the warm-up process: nothing (its start proves the fork server is ready)."""

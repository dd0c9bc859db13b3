"""``empc worker``: claim queued runs and execute each in its own child process.

One worker process runs up to ``--concurrency`` runs at a time, each in a child forked from a
fork server that has the heavy modules (casadi, torch, the environment) imported once. The worker
process itself does all database work, in one single-threaded loop:

- claims runs while it has free slots (and sweeps runs with expired leases every
  ``worker_sweep_interval_s``: every worker does, so a dead worker's runs come back);
- receives each child's records over a pipe and writes them in batches (``RunRecorder``), which
  also extends the lease; a batch is written at least every ``worker_heartbeat_interval_s``;
- on a lost lease (the run was requeued, claimed again, deleted) it kills that child and writes
  nothing more; on a cancel request seen at a write it asks the child to stop, and kills it after
  ``worker_cancel_grace_s``;
- a child that crashes, is OOM-killed or whose metrics are NaN ends its run ``failed`` with a
  readable error, and the worker goes on with the next run;
- SIGTERM / SIGINT: stop claiming, ask running runs to stop, let them finish for
  ``worker_shutdown_grace_s``, then kill the rest and requeue them (a second signal: at once).

A re-evaluation (``config.reevaluation``) names the checkpoints it scores relative to the data
directory; the worker hands the run's process a config with them resolved, and fails the run
without starting it when one is missing. ``run_ids`` restricts a worker to given runs (``empc
evaluate`` runs one re-evaluation in-process that way). ``Worker.execute`` runs one run that was
claimed elsewhere to its end (the Ray executor's task, ``worker.ray_executor``, does that on a
cluster node).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import socket
import sys
import time
import uuid
from collections.abc import Iterable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from types import FrameType
from typing import Any, assert_never

from sqlalchemy import Engine
from sqlalchemy.exc import IntegrityError, SQLAlchemyError

from db.engine import database_url_for_display, make_engine, upgrade_to_head
from db.queue import (
    Lease,
    LeaseLost,
    MetricBatch,
    NonFiniteMetric,
    RunStatus,
    claim,
    complete,
    fail,
    finish,
    release,
    requeue_stalled,
)
from db.settings import Settings
from worker.artifacts import MissingCheckpoint, artifact_rows, resolve_checkpoints
from worker.db_sink import STOP, EvaluationMessage, RunRecorder
from worker.outcome import (
    Abandoned,
    Cancelled,
    Completed,
    Failed,
    Outcome,
    Released,
    StopReason,
    decide_outcome,
)
from worker.provenance import environment_info
from worker.run_process import DEFAULT_RUN_FUNCTION, TEST_RUN_FUNCTION_ENV, run_child
from worker.study_hooks import StudyHooks

log = logging.getLogger("empc.worker")

REAP_TIMEOUT_S = 5.0  # after SIGKILL, how long to wait for the child to be gone
DB_RETRY_DELAY_S = 1.0  # after a database error, wait this long before the next try


# --- the worker ------------------------------------------------------------------------------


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


class Worker:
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
        self.engine = engine
        self.settings = settings
        self.concurrency = concurrency
        self.worker_id = worker_id or f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:6]}"
        self.run_function = run_function
        self.exit_when_idle = exit_when_idle
        self.slots: list[RunSlot] = []
        self.shutting_down = False
        self.shutdown_signals = 0
        self.environment = environment if environment is not None else environment_info()
        self.context = multiprocessing.get_context("forkserver")
        self.context.set_forkserver_preload(["worker.run_preload"])
        self._wakeup_read, self._wakeup_write = os.pipe()
        os.set_blocking(self._wakeup_read, False)
        os.set_blocking(self._wakeup_write, False)
        self._next_claim_at = 0.0
        self._next_sweep_at = 0.0
        self._queue_empty = False
        self.runs_finished = 0
        self.run_ids: frozenset[int] | None = None if run_ids is None else frozenset(run_ids)
        self._unclaimed: set[int] = set(self.run_ids or ())
        self.studies = StudyHooks(engine)  # hyperparameter studies: pruning, ask and tell
        self.cancel_requested = False  # execute(): the run is to stop as cancelled
        self.last_outcome = ""  # how the last finished run ended (for the log)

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
        with contextlib.suppress(OSError):  # a full pipe already wakes the loop
            os.write(self._wakeup_write, b"x")

    def request_cancel(self) -> None:
        """``execute``: stop the run as cancelled (async-signal-safe: a flag and a pipe byte)."""
        self.cancel_requested = True
        with contextlib.suppress(OSError):
            os.write(self._wakeup_write, b"x")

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
                    self.shutting_down or (self.exit_when_idle and self._queue_empty)
                ):
                    break
                self._step()
        finally:
            self._close()
        log.info("worker %s: stopped after %d runs", self.worker_id, self.runs_finished)
        return 0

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
        if not self.shutting_down and len(self.slots) < self.concurrency:
            deadlines.append(max(self._next_claim_at, now))
            deadlines.append(self._next_sweep_at)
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

    # --- claiming and sweeping ------------------------------------------------------------

    def _sweep_if_due(self) -> None:
        now = time.monotonic()
        if now < self._next_sweep_at:
            return
        self._next_sweep_at = now + self.settings.worker_sweep_interval_s
        sweep_stalled_runs(
            self.engine, [(slot.lease.run_id, slot.lease.attempt) for slot in self.slots]
        )
        self.studies.sweep()

    def _claim_if_free(self) -> None:
        while len(self.slots) < self.concurrency and time.monotonic() >= self._next_claim_at:
            try:
                lease = self._claim_one()
            except SQLAlchemyError as error:
                log.error("claim failed: %s", error)
                self._next_claim_at = time.monotonic() + DB_RETRY_DELAY_S
                return
            if lease is None:
                self._queue_empty = True
                self._next_claim_at = time.monotonic() + self.settings.worker_poll_interval_s
                return
            self._queue_empty = False
            self._start(lease, claimed_at=time.monotonic())

    def _claim_one(self) -> Lease | None:
        """The next run: the oldest queued one, or with ``run_ids`` the oldest of those left."""
        return claim_next(
            self.engine,
            self.worker_id,
            self.settings.worker_lease_s,
            environment=self.environment,
            unclaimed=None if self.run_ids is None else self._unclaimed,
        )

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

    # --- one run --------------------------------------------------------------------------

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
        self._next_claim_at = 0.0  # a slot is free: claim at once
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

    def _kill_all(self) -> None:
        """Last resort on the way out (also after an unexpected error): no orphaned runs."""
        for slot in self.slots:
            if slot.process.is_alive():
                slot.process.kill()
            slot.process.join(REAP_TIMEOUT_S)


def sweep_stalled_runs(engine: Engine, held: list[tuple[int, int]]) -> None:
    """Requeue (or end) the runs whose lease expired, but the ``held`` (run id, attempt) pairs
    the caller knows to be alive; a database error is logged (the next sweep tries again)."""
    try:
        for stalled in requeue_stalled(engine, exclude=held):
            log.warning(
                "run %d attempt %d (worker %s): lease expired -> %s",
                stalled.run_id,
                stalled.attempt,
                stalled.worker_id,
                stalled.new_status.value,
            )
    except SQLAlchemyError as error:
        log.error("stalled-run sweep failed: %s", error)


def claim_next(
    engine: Engine,
    worker_id: str,
    lease_s: float,
    *,
    environment: dict[str, Any] | None,
    unclaimed: set[int] | None,
) -> Lease | None:
    """Claim the next queued run, or with ``unclaimed`` (a worker's ``run_ids`` not tried yet;
    each tried id is removed) the oldest of those that is still queued."""
    if unclaimed is None:
        return claim(engine, worker_id, lease_s=lease_s, environment=environment)
    for run_id in sorted(unclaimed):
        unclaimed.discard(run_id)
        lease = claim(engine, worker_id, lease_s=lease_s, environment=environment, run_id=run_id)
        if lease is not None:
            return lease
        log.warning("run %d: not queued (taken, finished or deleted); skipped", run_id)
    return None


def _fork_server_probe() -> None:
    """Target of the warm-up process: nothing (its start proves the fork server is ready)."""


# --- CLI -------------------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--concurrency", type=int, default=1, help="Runs executed at the same time (default 1)."
    )
    parser.add_argument(
        "--database-url", default=None, help="Default: EMPC_DATABASE_URL or the SQLite file."
    )
    parser.add_argument(
        "--worker-id", default=None, help="Name recorded on claimed runs (default host:pid:random)."
    )
    parser.add_argument(
        "--exit-when-idle",
        action="store_true",
        help="Exit once the queue is empty and no run is left.",
    )
    parser.add_argument(
        "--run-id",
        type=int,
        action="append",
        dest="run_ids",
        default=None,
        metavar="ID",
        help="Claim only this run (repeatable); one that is not queued is skipped.",
    )
    parser.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local: child processes of this worker (default); ray: each run a Ray task on "
        "any node of a Ray cluster (docs/deploy.md).",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="--executor ray: the cluster to join (host:port, or 'auto'; default: RAY_ADDRESS, "
        "else a local Ray instance started for this worker).",
    )
    parser.add_argument(
        "--max-concurrent",
        type=int,
        default=None,
        metavar="N",
        help="--executor ray: runs submitted at once (default: the cluster's CPUs / "
        "--cpus-per-run).",
    )
    parser.add_argument(
        "--cpus-per-run",
        type=float,
        default=None,
        metavar="C",
        help="--executor ray: CPUs Ray reserves for each run's task (default 1).",
    )


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(
        level=logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    if args.concurrency < 1:
        print("empc worker: --concurrency must be >= 1", file=sys.stderr)
        return 2
    logging.getLogger("alembic").setLevel(logging.WARNING)
    settings = Settings()
    url = args.database_url or settings.resolved_database_url
    run_function = os.environ.get(TEST_RUN_FUNCTION_ENV) or DEFAULT_RUN_FUNCTION
    if run_function != DEFAULT_RUN_FUNCTION:
        log.warning(
            "%s=%s: TEST ONLY, runs do not execute worker.training.train",
            TEST_RUN_FUNCTION_ENV,
            run_function,
        )
    executor = getattr(args, "executor", "local")
    ray_options = (args.ray_address, args.max_concurrent, args.cpus_per_run)
    if executor == "local" and any(option is not None for option in ray_options):
        print(
            "empc worker: --ray-address, --max-concurrent and --cpus-per-run need --executor ray",
            file=sys.stderr,
        )
        return 2
    if executor == "ray" and args.max_concurrent is not None and args.max_concurrent < 1:
        print("empc worker: --max-concurrent must be >= 1", file=sys.stderr)
        return 2
    if executor == "ray" and args.cpus_per_run is not None and not args.cpus_per_run > 0:
        print("empc worker: --cpus-per-run must be > 0", file=sys.stderr)
        return 2
    engine = make_engine(url)
    try:
        upgrade_to_head(engine)
        log.info("database %s at head", database_url_for_display(url))
        if executor == "ray":
            from worker.ray_executor import run_dispatcher

            return run_dispatcher(engine, settings, url, args, run_function)
        worker = Worker(
            engine,
            settings,
            concurrency=args.concurrency,
            worker_id=args.worker_id,
            run_function=run_function,
            exit_when_idle=args.exit_when_idle,
            run_ids=getattr(args, "run_ids", None),
        )
        worker.install_signal_handlers()
        return worker.run()
    finally:
        engine.dispose()

"""``empc worker --executor ray``: queued runs executed as Ray tasks across a cluster.

The database stays the system of record. One dispatcher process (``RayDispatcher``) claims runs
exactly as the local worker does (``db.queue.claim``: the same priority order, attempt counter
and lease) and submits each one as a Ray task (``execute_on_node``) that any node of the cluster
with ``--cpus-per-run`` free CPUs may take, at most ``--max-concurrent`` at a time.

The task does on its node what a local worker does for one run (``RunExecutor.execute``): it runs
the training in a child process, writes every record itself through the same fenced recorder
(run id, attempt) straight to the database, heartbeats the lease, honours cancel requests and
writes the outcome. It first records where it runs (``db.queue.record_placement``: the node's
software and the Ray node id and address, under ``environment.placement``, every attempt's in
``environment.placements``).

The dispatcher meanwhile:

- heartbeats the leases of its tasks too, so a task that waits in Ray's queue for a free CPU
  keeps its run; a cancel request seen there reaches the task as ``ray.cancel`` (SIGINT in the
  task, which stops the run as cancelled, with what it reported), and a task that has not ended
  ``cancel_grace`` + ``CANCEL_FORCE_MARGIN_S`` later is killed (``ray.cancel(force=True)``) and
  its run written cancelled;
- settles each finished task: a task that raised fails its run with the task's error; a lost
  task (its node removed or dead, its worker process killed or out of memory, cancelled by
  someone else) hands the run back for another attempt at once (``db.queue.hand_back``: the
  rules of an expired lease; the next attempt's records are its own, so nothing is duplicated);
- sweeps expired leases like every worker (a dead dispatcher's runs come back: Ray kills the
  tasks of a driver that went away, and their leases then expire);
- on SIGTERM stops claiming, lets its tasks finish for ``worker_shutdown_grace_s``, then kills
  them and gives their runs back to the queue (``release``).

Every ``EMPC_*`` variable of the dispatcher's environment (and ``PYTHONPATH``) is passed to its
tasks (``runtime_env``), so the nodes run with the dispatcher's settings; ``EMPC_DATA_DIR`` must
name the same shared directory on every node for checkpoints to reach the dashboard.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import signal
import sys
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from types import FrameType
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.exc import SQLAlchemyError

from db.queue import (
    Lease,
    LeaseLost,
    RunStatus,
    fail,
    finish,
    hand_back,
    heartbeat,
    record_placement,
    release,
)
from db.settings import Settings
from worker.runner.claims import Claimer

log = logging.getLogger("empc.worker.ray")

EXECUTOR_LOCAL = "local"
EXECUTOR_RAY = "ray"
EXECUTORS = (EXECUTOR_LOCAL, EXECUTOR_RAY)
DEFAULT_CPUS_PER_RUN = 1.0  # a run trains on one torch thread (and its MPC on the same core)
CANCEL_FORCE_MARGIN_S = 5.0  # beyond the cancel grace: the task is killed, the run cancelled
SHUTDOWN_RELEASE_REASON = "the Ray dispatcher shut down before the run finished"
FORWARDED_ENV_PREFIX = "EMPC_"
FORWARDED_ENV_NAMES = ("PYTHONPATH",)
MAX_TASK_ERROR_CHARS = 8000


# --- the task: one run on a node ---------------------------------------------------------


def _check_run_function(run_function: str) -> None:
    """Raise when ``run_function`` ("module:function") cannot be found on this node (without
    importing it: the run's process imports it)."""
    module_name, _, function_name = run_function.partition(":")
    if not module_name or not function_name:
        raise ValueError(f"run function {run_function!r}: expected 'module:function'")
    if importlib.util.find_spec(module_name) is None:
        raise ModuleNotFoundError(f"run function {run_function!r}: no module {module_name!r}")


def node_placement() -> dict[str, Any]:
    """Where this Ray task runs: the executor, the Ray node id and the node's address."""
    import ray

    return {
        "executor": EXECUTOR_RAY,
        "node_id": ray.get_runtime_context().get_node_id(),
        "node_address": ray.util.get_node_ip_address(),
        "pid": os.getpid(),
    }


# A Ray worker process executes many tasks in turn: it keeps its engines (one per database URL)
# and its software description (git and package versions) between them.
_engines: dict[str, Engine] = {}
_environment: dict[str, Any] = {}
_fork_server_started: list[bool] = []  # non-empty once this process's fork server runs


def _node_engine(database_url: str) -> Engine:
    from db.engine import make_engine

    if database_url not in _engines:
        _engines[database_url] = make_engine(database_url)
    return _engines[database_url]


def _node_environment() -> dict[str, Any]:
    from worker.runner.provenance import environment_info

    if not _environment:
        _environment.update(environment_info())
    return dict(_environment)


@contextlib.contextmanager
def _main_module_hidden() -> Iterator[None]:
    """Keep multiprocessing from importing a Ray worker's ``__main__`` in every run process.

    A Ray worker's main module is Ray's worker script; the fork server's children import the
    parent's main module by its ``__file__`` before they run, which costs each run process
    0.3 s and Ray's memory. Without ``__file__`` they skip that (the run needs nothing of it).
    """
    main = sys.modules["__main__"]
    saved = main.__dict__.pop("__file__", None)
    try:
        yield
    finally:
        if saved is not None:
            main.__file__ = saved


def execute_on_node(database_url: str, lease: Lease, run_function: str) -> dict[str, Any]:
    """The Ray task: run the claimed run ``lease`` to its end on this node
    (``RunExecutor.execute``, the unit the local worker loop runs each of its runs with).

    Raises when the run cannot start here (its run function missing, the database unreachable):
    the dispatcher then fails the run with this task's error.
    """
    from worker.runner.execution import RunExecutor

    _check_run_function(run_function)
    placement = node_placement()
    engine = _node_engine(database_url)
    environment = _node_environment()
    try:
        record_placement(engine, lease, environment, placement)
    except LeaseLost:
        return {"outcome": "lease lost", **placement}
    executor = RunExecutor(engine, Settings(), run_function=run_function)
    previous = signal.signal(signal.SIGINT, lambda _s, _f: executor.request_cancel())
    try:
        with _main_module_hidden():
            outcome = executor.execute(lease, warm_up=not _fork_server_started)
            _fork_server_started.append(True)
    finally:
        signal.signal(signal.SIGINT, previous)
    return {"outcome": outcome, **placement}


# --- the dispatcher ------------------------------------------------------------------------


@dataclass
class InFlight:
    """One run the dispatcher has submitted: its lease, Ray task and what it asked of it."""

    lease: Lease
    ref: Any  # ray.ObjectRef
    next_heartbeat_at: float
    cancel_sent_at: float | None = None  # ray.cancel (graceful) sent
    forced: str | None = None  # why the dispatcher killed it: "cancel" or "shutdown"


def forwarded_environment(environ: dict[str, str] | None = None) -> dict[str, str]:
    """The dispatcher's ``EMPC_*`` variables and ``PYTHONPATH``: the tasks' environment."""
    source = os.environ if environ is None else environ
    return {
        name: value
        for name, value in source.items()
        if name.startswith(FORWARDED_ENV_PREFIX) or name in FORWARDED_ENV_NAMES
    }


class RayDispatcher:
    """Claims queued runs and executes each as a Ray task (see the module docstring)."""

    def __init__(
        self,
        engine: Engine,
        settings: Settings,
        database_url: str,
        *,
        worker_id: str,
        run_function: str,
        address: str | None = None,
        max_concurrent: int | None = None,
        cpus_per_run: float = DEFAULT_CPUS_PER_RUN,
        exit_when_idle: bool = False,
        run_ids: Iterable[int] | None = None,
    ) -> None:
        if max_concurrent is not None and max_concurrent < 1:
            raise ValueError("--max-concurrent: must be >= 1")
        if cpus_per_run <= 0:
            raise ValueError("--cpus-per-run: must be > 0")
        self.engine = engine
        self.settings = settings
        self.database_url = database_url
        self.worker_id = worker_id
        self.run_function = run_function
        self.address = address
        self.max_concurrent = max_concurrent or 1  # None: the cluster's CPUs, set in run()
        self._size_from_cluster = max_concurrent is None
        self.cpus_per_run = cpus_per_run
        self.exit_when_idle = exit_when_idle
        # No environment at the claim: the task records its node's (and keeps earlier
        # attempts' placements).
        self.claimer = Claimer(engine, settings, worker_id, environment=None, run_ids=run_ids)
        self.inflight: list[InFlight] = []
        self.shutting_down = False
        self.shutdown_deadline: float | None = None
        self.runs_finished = 0
        self._task: Any = None

    # --- signals ------------------------------------------------------------------------

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)

    def _on_signal(self, _signum: int, _frame: FrameType | None) -> None:
        if self.shutting_down:  # a second signal: at once
            self.shutdown_deadline = 0.0
        self.shutting_down = True

    # --- loop ---------------------------------------------------------------------------

    def run(self) -> int:
        import ray

        ray.init(
            address=self.address,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
        )
        # After ray.init: Ray's core worker installs its own SIGTERM handler (it logs and exits),
        # which would take the runs down without giving them back.
        self.install_signal_handlers()
        self._task = ray.remote(execute_on_node).options(
            num_cpus=self.cpus_per_run,
            max_retries=0,  # the database decides about another attempt, not Ray
            retry_exceptions=False,
            runtime_env={"env_vars": forwarded_environment()},
        )
        cluster = ray.cluster_resources()
        if self._size_from_cluster:
            self.max_concurrent = max(1, int(float(cluster.get("CPU", 0.0)) // self.cpus_per_run))
        log.info(
            "ray dispatcher %s: cluster %s with %g CPUs, up to %d runs of %g CPUs, run function %s",
            self.worker_id,
            self.address or "(local)",
            float(cluster.get("CPU", 0.0)),
            self.max_concurrent,
            self.cpus_per_run,
            self.run_function,
        )
        try:
            while True:
                if self.shutting_down:
                    self._shut_down_step()
                else:
                    self._sweep_if_due()
                    self._claim_if_free()
                if not self.inflight and (
                    self.shutting_down or (self.exit_when_idle and self.claimer.queue_empty)
                ):
                    break
                self._wait_and_settle()
                self._heartbeat_due()
        finally:
            self._abandon_all()
            ray.shutdown()
        log.info("ray dispatcher %s: stopped after %d runs", self.worker_id, self.runs_finished)
        return 0

    def _wait_and_settle(self) -> None:
        import ray

        timeout = self.settings.worker_poll_interval_s
        if not self.inflight:
            time.sleep(timeout)
            return
        refs = [item.ref for item in self.inflight]
        ready, _ = ray.wait(refs, num_returns=len(refs), timeout=timeout)
        for ref in ready:
            item = next(i for i in self.inflight if i.ref == ref)
            self._settle(item)

    # --- claiming and sweeping ----------------------------------------------------------

    def _sweep_if_due(self) -> None:
        self.claimer.sweep_if_due([(i.lease.run_id, i.lease.attempt) for i in self.inflight])

    def _claim_if_free(self) -> None:
        self.claimer.claim_while(lambda: len(self.inflight) < self.max_concurrent, self._submit)

    def _submit(self, lease: Lease) -> None:
        ref = self._task.remote(self.database_url, lease, self.run_function)
        log.info("run %d attempt %d: submitted to Ray", lease.run_id, lease.attempt)
        self.inflight.append(
            InFlight(
                lease,
                ref,
                next_heartbeat_at=time.monotonic() + self.settings.worker_heartbeat_interval_s,
            )
        )

    # --- heartbeats and cancel ----------------------------------------------------------

    def _heartbeat_due(self) -> None:
        import ray

        now = time.monotonic()
        for item in list(self.inflight):
            if item.forced is not None:
                continue
            if item.cancel_sent_at is not None:
                limit = self.settings.worker_cancel_grace_s + CANCEL_FORCE_MARGIN_S
                if now - item.cancel_sent_at > limit:
                    log.warning(
                        "run %d: its task did not stop after the cancel; killing it",
                        item.lease.run_id,
                    )
                    item.forced = "cancel"
                    ray.cancel(item.ref, force=True)
            if now < item.next_heartbeat_at:
                continue
            item.next_heartbeat_at = now + self.settings.worker_heartbeat_interval_s
            try:
                beat = heartbeat(self.engine, item.lease, lease_s=self.settings.worker_lease_s)
            except LeaseLost:
                # Its task wrote the outcome (its result is on the way) or the run was requeued,
                # deleted or claimed again: the task stops writing on its own at its next write.
                continue
            except SQLAlchemyError as error:
                log.error("run %d: heartbeat failed (will retry): %s", item.lease.run_id, error)
                continue
            if beat.cancel_requested and item.cancel_sent_at is None:
                log.info("run %d: cancel requested; ray.cancel", item.lease.run_id)
                item.cancel_sent_at = now
                ray.cancel(item.ref)  # SIGINT in the task: it stops the run as cancelled

    # --- a task ended -------------------------------------------------------------------

    def _settle(self, item: InFlight) -> None:
        import ray
        from ray.exceptions import RayError, RayTaskError, TaskCancelledError

        self.inflight.remove(item)
        self.runs_finished += 1
        self.claimer.claim_now()
        lease = item.lease
        try:
            value = ray.get(item.ref)
        except TaskCancelledError:
            self._after_forced(item)
            return
        except RayTaskError as error:
            text = f"the run's Ray task raised: {error}"[-MAX_TASK_ERROR_CHARS:]
            log.error("run %d attempt %d: %s", lease.run_id, lease.attempt, text.splitlines()[0])
            with contextlib.suppress(LeaseLost, SQLAlchemyError):
                fail(self.engine, lease, text)
            return
        except RayError as error:
            if item.forced is not None:
                self._after_forced(item)
                return
            reason = f"its Ray task was lost ({type(error).__name__}: {_first_line(error)})"
            self._hand_back(lease, reason)
            return
        log.info(
            "run %d attempt %d: %s on node %s (%s)",
            lease.run_id,
            lease.attempt,
            value.get("outcome"),
            str(value.get("node_id", ""))[:12],
            value.get("node_address"),
        )

    def _after_forced(self, item: InFlight) -> None:
        """A task the dispatcher killed (or somebody cancelled) is gone: end its run."""
        lease = item.lease
        reason = item.forced or ("cancel" if item.cancel_sent_at is not None else None)
        try:
            if reason == "cancel":
                finish(self.engine, lease, RunStatus.CANCELLED, stopped_early=True)
                log.info("run %d attempt %d: cancelled", lease.run_id, lease.attempt)
            elif reason == "shutdown":
                status = release(self.engine, lease, SHUTDOWN_RELEASE_REASON)
                log.info("run %d attempt %d: released (%s)", lease.run_id, lease.attempt, status)
            else:
                self._hand_back(lease, "its Ray task was cancelled outside the dispatcher")
        except LeaseLost:
            pass  # the task wrote its outcome before it went
        except SQLAlchemyError as error:
            log.error(
                "run %d: could not write its end (its lease expires): %s", lease.run_id, error
            )

    def _hand_back(self, lease: Lease, reason: str) -> None:
        try:
            status = hand_back(self.engine, lease, reason)
        except LeaseLost:
            log.info("run %d attempt %d: %s (already ended)", lease.run_id, lease.attempt, reason)
            return
        except SQLAlchemyError as error:
            log.error("run %d: hand back failed (its lease expires): %s", lease.run_id, error)
            return
        log.warning(
            "run %d attempt %d: %s -> %s", lease.run_id, lease.attempt, reason, status.value
        )

    # --- shutdown -----------------------------------------------------------------------

    def _shut_down_step(self) -> None:
        import ray

        now = time.monotonic()
        if self.shutdown_deadline is None:
            self.shutdown_deadline = now + self.settings.worker_shutdown_grace_s
            log.info(
                "ray dispatcher %s: shutting down (%d running, grace %.1f s)",
                self.worker_id,
                len(self.inflight),
                self.settings.worker_shutdown_grace_s,
            )
        if now < self.shutdown_deadline:
            return
        for item in self.inflight:
            if item.forced is None:
                item.forced = "shutdown"
                ray.cancel(item.ref, force=True)

    def _abandon_all(self) -> None:
        """On the way out (also after an unexpected error): kill what is left, release it."""
        import ray

        for item in list(self.inflight):
            with contextlib.suppress(Exception):
                ray.cancel(item.ref, force=True)
            with contextlib.suppress(LeaseLost, SQLAlchemyError):
                release(self.engine, item.lease, SHUTDOWN_RELEASE_REASON)
        self.inflight.clear()


def run_dispatcher(
    engine: Engine, settings: Settings, database_url: str, args: Any, run_function: str
) -> int:
    """``empc worker --executor ray``: run a dispatcher with the command's options."""
    import socket

    worker_id = args.worker_id or f"ray:{socket.gethostname()}:{os.getpid()}"
    dispatcher = RayDispatcher(
        engine,
        settings,
        database_url,
        worker_id=worker_id,
        run_function=run_function,
        address=args.ray_address or os.environ.get("RAY_ADDRESS") or None,
        max_concurrent=args.max_concurrent,
        cpus_per_run=args.cpus_per_run or DEFAULT_CPUS_PER_RUN,
        exit_when_idle=args.exit_when_idle,
        run_ids=getattr(args, "run_ids", None),
    )
    return dispatcher.run()


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__

"""``empc worker``: claim queued runs from the database and execute them (locally, or as Ray
tasks across a cluster with ``--executor ray``)."""

from __future__ import annotations

import argparse
import logging
import sys

from db.engine import database_url_for_display, make_engine, upgrade_to_head
from db.settings import Settings
from worker.runner.run_process import TestRunFunctionRefused, run_function_from_environment

log = logging.getLogger("empc.worker")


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
    try:
        run_function = run_function_from_environment()
    except TestRunFunctionRefused as error:
        print(f"empc worker: {error}", file=sys.stderr)
        return 2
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
            from worker.runner.ray_dispatcher import run_dispatcher

            return run_dispatcher(engine, settings, url, args, run_function)
        from worker.runner.worker_loop import Worker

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

"""``empc reproduce``: queue a named grid as one sweep and run it.

``--grid table1`` (default) is the paper's Table I; ``extended`` and ``robust`` go beyond the paper
(``worker.config.grids.GRIDS`` lists them with their planners). Each grid and budget (and learner choice) is its own named
sweep; a larger ``--seeds`` grows it by the missing seeds' runs.

Re-running the same command resumes: finished runs are kept, failed or cancelled ones are
requeued, missing ones are added (``db.sweeps.ensure_sweep``, the planner ``POST
/api/reproduce`` uses too); ``--dry-run`` prints what it would do and writes nothing. With
``--workers N`` (default 2) the command starts N local worker processes for the duration; with
``--workers 0`` it relies on workers already running against the same database (``empc serve``
or ``empc worker``). With ``--executor ray --ray-address ADDR`` it starts one Ray dispatcher
(``empc worker --executor ray``) instead, and the grid's runs execute as tasks across that
cluster.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from pydantic import ValidationError
from sqlalchemy import Engine

from db import queries
from db.engine import make_engine, read_session, upgrade_to_head
from db.errors import RunNotFound
from db.restore_export import SweepRestore, restore_sweep
from db.settings import get_settings
from db.sweeps import PlannedCell, SweepPlan, SweepPreview, cells_of, ensure_sweep, sweep_status
from worker.config import RunConfig, validation_error_location
from worker.config.grids import (
    GRID_NAMES,
    GRIDS,
    check_rerun_label,
    grid_runs,
    plan_sweep,
    reproduce_sweep_name,
    rerun_sweep,
)
from worker.config.grids.planning import BUDGETS, DEFAULT_GRID_SEEDS, EXTENDED_DEFAULT_LEARNERS

POLL_INTERVAL_S = 1.0
WORKER_STOP_GRACE_S = 30.0


def _learner_list(text: str) -> tuple[str, ...]:
    learners = tuple(part.strip() for part in text.split(",") if part.strip())
    try:
        grid_runs("extended", "short", 1, learners)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix("learners: ")) from None
    return learners


def _rerun_label(text: str) -> str:
    try:
        return check_rerun_label(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--grid",
        choices=GRID_NAMES,
        default="table1",
        help="; ".join(f"{grid.name}: {grid.summary}" for grid in GRIDS.values()),
    )
    parser.add_argument(
        "--learners",
        type=_learner_list,
        default=EXTENDED_DEFAULT_LEARNERS,
        help="Comma-separated learners of the extended grid's rho_c sweep "
        f"(default {','.join(EXTENDED_DEFAULT_LEARNERS)}; the other grids plan every learner).",
    )
    parser.add_argument(
        "--config",
        type=_config_file,
        default=None,
        metavar="FILE",
        help="The configuration a grid of one configuration sweeps (--grid tradeoff): a RunConfig "
        "JSON file such as docs/results/best_trigger_rho_0.01.json.",
    )
    parser.add_argument(
        "--seeds",
        type=int,
        default=DEFAULT_GRID_SEEDS,
        help=f"Seeds per learner and rho_c (default {DEFAULT_GRID_SEEDS}).",
    )
    parser.add_argument(
        "--budget",
        choices=BUDGETS,
        default="paper",
        help="paper: the paper's training budgets; short: a smoke version (minutes).",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=2,
        help="Local worker processes to start for the grid (0: use workers already running).",
    )
    parser.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local: --workers local worker processes (default); ray: one Ray dispatcher that "
        "runs the grid on the cluster at --ray-address.",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="--executor ray: the cluster (host:port or 'auto'; default RAY_ADDRESS, else a "
        "local Ray instance).",
    )
    parser.add_argument(
        "--max-concurrent",
        type=int,
        default=None,
        metavar="N",
        help="--executor ray: runs at once (default: the cluster's CPUs).",
    )
    parser.add_argument(
        "--rerun",
        type=_rerun_label,
        default=None,
        metavar="LABEL",
        help="Run the grid again from scratch in a sweep of its own, named after the grid's sweep "
        "and LABEL (e.g. to time a code change against the grid's earlier sweep); the same "
        "LABEL resumes it. Its runs carry the grid's run names, so a report that is given both "
        "sweeps counts each cell once, from the lower sweep id.",
    )
    parser.add_argument("--no-wait", action="store_true", help="Queue the sweep and return.")
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="Print what planning the sweep would do (new, requeued, kept runs); write nothing.",
    )
    parser.add_argument(
        "--timeout-s", type=float, default=None, help="Give up waiting after this long."
    )
    parser.add_argument(
        "--restore-from",
        type=Path,
        default=None,
        metavar="DIR",
        help="Before planning, restore the grid's finished runs from an `empc report` CSV export "
        "(DIR/runs.csv, DIR/evaluation_episodes.csv, e.g. docs/results) when the database they "
        "ran in is gone: summaries and evaluation episodes, no traces or checkpoints.",
    )
    parser.add_argument(
        "--restore-sweep",
        type=int,
        default=None,
        metavar="ID",
        help="With --restore-from: take only the export's rows of this sweep id (as the export "
        "numbers them), e.g. to restore a grid and its --rerun, whose runs share names, each "
        "into its own sweep.",
    )
    parser.add_argument(
        "--restore-only",
        action="store_true",
        help="With --restore-from: restore, and queue nothing (to look at the results).",
    )


def sweep_name(budget: str) -> str:
    return reproduce_sweep_name("table1", budget)


def _sweep(
    grid: str,
    budget: str,
    seeds: int,
    learners: tuple[str, ...],
    config: RunConfig | None = None,
    rerun: str | None = None,
) -> tuple[str, dict[str, Any], list[PlannedCell]]:
    """(name, description, cells) of a named grid's sweep, as ``POST /api/reproduce`` plans it;
    ``rerun``: the same cells in a sweep of their own (see ``--rerun``)."""
    planned = rerun_sweep(plan_sweep(grid, budget, seeds, learners, config), rerun)
    return planned.name, planned.description, cells_of(planned.runs)


def plan_grid(
    engine: Engine,
    grid: str,
    budget: str,
    seeds: int,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
    config: RunConfig | None = None,
    rerun: str | None = None,
) -> SweepPlan:
    """Plan the named grid as its sweep: create it, or resume and grow it."""
    return ensure_sweep(engine, *_sweep(grid, budget, seeds, learners, config, rerun))


def preview_grid(
    engine: Engine,
    grid: str,
    budget: str,
    seeds: int,
    learners: tuple[str, ...] = EXTENDED_DEFAULT_LEARNERS,
    config: RunConfig | None = None,
    rerun: str | None = None,
) -> SweepPreview:
    """What ``plan_grid`` would do, written nowhere (``--dry-run``)."""
    return ensure_sweep(engine, *_sweep(grid, budget, seeds, learners, config, rerun), dry_run=True)


def _config_file(text: str) -> RunConfig:
    """``--config FILE``: a RunConfig JSON file (e.g. docs/results/best_trigger_rho_0.01.json)."""
    try:
        data = json.loads(Path(text).read_text())
    except OSError as error:
        raise argparse.ArgumentTypeError(f"cannot read {text}: {error.strerror}") from None
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"{text} is not JSON: {error}") from None
    try:
        return RunConfig.model_validate(data)
    except ValidationError as error:
        where, message = validation_error_location(error)
        raise argparse.ArgumentTypeError(f"{text}: {where}: {message}") from None


def _restore(engine: Engine, args: argparse.Namespace) -> dict[str, Any]:
    """Restore the grid's runs that the export in ``args.restore_from`` holds (``--dry-run``:
    count them, write nothing); what was done, for printing."""
    name, description, cells = _sweep(
        args.grid, args.budget, args.seeds, args.learners, args.config, args.rerun
    )
    result = restore_sweep(
        engine, name, description, cells, args.restore_from, args.restore_sweep, args.dry_run
    )
    return restore_summary(args.restore_from, result)


def restore_summary(directory: Path, result: SweepRestore) -> dict[str, Any]:
    """What restoring one sweep did, as the command prints it."""
    summary: dict[str, Any] = {
        "restore_from": str(directory),
        "sweep": result.sweep,
        "planned": result.planned,
        "in_export": result.in_export,
        "not_in_export": result.not_in_export,
        "exported_twice": result.exported_twice,
    }
    if result.dry_run:
        return {"dry_run": True, **summary}
    return {
        **summary,
        "sweep_id": result.sweep_id,
        "restored": result.restored,
        "already_present": result.already_present,
    }


def plan_table_one(engine: Engine, budget: str, seeds: int) -> SweepPlan:
    return plan_grid(engine, "table1", budget, seeds)


def _start_workers(count: int) -> list[subprocess.Popen[bytes]]:
    return [
        subprocess.Popen([sys.executable, "-m", "worker.cli", "worker", "--concurrency", "1"])
        for _ in range(count)
    ]


def _start_ray_dispatcher(args: argparse.Namespace) -> list[subprocess.Popen[bytes]]:
    command = [sys.executable, "-m", "worker.cli", "worker", "--executor", "ray"]
    if args.ray_address:
        command += ["--ray-address", args.ray_address]
    if args.max_concurrent is not None:
        command += ["--max-concurrent", str(args.max_concurrent)]
    return [subprocess.Popen(command)]


def _stop_workers(workers: Sequence[subprocess.Popen[bytes]]) -> None:
    for process in workers:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + WORKER_STOP_GRACE_S
    for process in workers:
        try:
            process.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            process.kill()


def _print_progress(counts: dict[str, int], started: float) -> None:
    total = sum(counts.values())
    done = counts["succeeded"] + counts["failed"] + counts["cancelled"]
    line = (
        f"\r[{done}/{total}] succeeded {counts['succeeded']}  running {counts['running']}  "
        f"queued {counts['queued']}  failed {counts['failed']}  {time.monotonic() - started:6.0f} s"
    )
    print(line, end="", file=sys.stderr, flush=True)


def _summary_rows(engine: Engine, run_ids: Sequence[int]) -> list[dict[str, object]]:
    """The runs' summaries (runs deleted meanwhile are left out)."""
    with read_session(engine) as session:
        rows = []
        for run_id in run_ids:
            try:
                run = queries.get_run(session, run_id)
            except RunNotFound:
                continue
            rows.append(
                {"id": run.id, "name": run.name, "status": run.status, **(run.summary or {})}
            )
        return rows


def main(args: argparse.Namespace) -> int:
    if args.executor == "local" and (args.ray_address or args.max_concurrent is not None):
        print("reproduce: --ray-address and --max-concurrent need --executor ray", file=sys.stderr)
        return 2
    if args.max_concurrent is not None and args.max_concurrent < 1:
        print("reproduce: --max-concurrent must be >= 1", file=sys.stderr)
        return 2
    settings = get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    engine = make_engine(settings.resolved_database_url)
    upgrade_to_head(engine)
    try:  # a grid that cannot be planned from these arguments: say which, before any write
        plan_sweep(args.grid, args.budget, args.seeds, args.learners, args.config)
    except ValueError as error:
        print(f"reproduce: {error}", file=sys.stderr)
        return 2
    if args.restore_sweep is not None and args.restore_from is None:
        print("reproduce: --restore-sweep: give --restore-from DIR", file=sys.stderr)
        return 2
    if args.restore_from is not None:
        try:
            restored = _restore(engine, args)
        except (OSError, ValueError, KeyError) as error:
            print(f"reproduce: --restore-from: {error}", file=sys.stderr)
            return 2
        print(json.dumps(restored), file=sys.stderr if not args.restore_only else sys.stdout)
        if args.restore_only:
            return 0
    elif args.restore_only:
        print("reproduce: --restore-only: give --restore-from DIR", file=sys.stderr)
        return 2
    if args.dry_run:
        preview = preview_grid(
            engine, args.grid, args.budget, args.seeds, args.learners, args.config, args.rerun
        )
        summary = {
            "dry_run": True,
            "name": preview.name,
            "sweep_id": preview.sweep_id,
            "planned": preview.planned,
            "new": len(preview.new),
            "requeued": len(preview.requeued),
            "kept": len(preview.kept),
        }
        print(json.dumps(summary))
        return 0
    plan = plan_grid(
        engine, args.grid, args.budget, args.seeds, args.learners, args.config, args.rerun
    )
    print(
        f"sweep {plan.sweep_id}: {len(plan.run_ids)} runs ({len(plan.created)} new, "
        f"{len(plan.requeued)} requeued, {len(plan.kept)} kept)",
        file=sys.stderr,
    )
    if args.no_wait:
        print(json.dumps({"sweep_id": plan.sweep_id, "run_ids": plan.run_ids}))
        return 0
    # SIGTERM ends the wait like Ctrl-C, so the local workers are stopped and hand runs back.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    if args.executor == "ray":
        workers = _start_ray_dispatcher(args)
    else:
        workers = _start_workers(args.workers) if args.workers > 0 else []
    started = time.monotonic()
    try:
        while True:
            counts = sweep_status(engine, plan.sweep_id)
            _print_progress(counts, started)
            if counts["queued"] == 0 and counts["running"] == 0:
                break
            if args.timeout_s is not None and time.monotonic() - started > args.timeout_s:
                print("\nreproduce: timed out; re-run the same command to resume", file=sys.stderr)
                return 3
            if workers and all(w.poll() is not None for w in workers):
                print("\nreproduce: every worker it started exited", file=sys.stderr)
                return 4
            time.sleep(POLL_INTERVAL_S)
    except KeyboardInterrupt:
        print("\nreproduce: interrupted; re-run the same command to resume", file=sys.stderr)
        return 130
    finally:
        _stop_workers(workers)
    print(file=sys.stderr)
    rows = _summary_rows(engine, plan.run_ids)
    failed = [row for row in rows if row["status"] != "succeeded"]
    elapsed = time.monotonic() - started
    print(
        json.dumps(
            {
                "sweep_id": plan.sweep_id,
                "runs": len(rows),
                "failed": len(failed),
                "wall_time_s": round(elapsed, 1),
            }
        )
    )
    for row in failed:
        print(f"not succeeded: run {row['id']} {row['name']} ({row['status']})", file=sys.stderr)
    if os.environ.get("EMPC_REPRODUCE_ALLOW_FAILED"):
        return 0
    return 1 if failed else 0

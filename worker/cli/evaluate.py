"""``empc evaluate RUN_ID``: re-evaluate a finished learned run's stored checkpoints.

The stored final and best checkpoints are scored under the run's evaluation settings with
``--set dotted.key=value`` overrides applied (for example ``evaluation.action_selection=greedy``,
``evaluation.test_starts=100``). Anything the policy was trained on (scenario, MPC, observation,
rho_c, hyperparameters) is refused, naming the field. The re-evaluation is queued as a run of its
own (tag ``re-evaluation``, ``source_run_id`` = RUN_ID), so the dashboard shows it on the source
run's page, exactly as ``POST /api/runs/{id}/evaluations`` does; this command then executes it
in-process with a local worker that claims only that run (``--no-wait``: leave it to the
workers already running) and prints its summary (``--json``: one JSON object on the last line).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import Any

from pydantic import ValidationError

from db.engine import make_engine, read_session, upgrade_to_head
from db.evaluations import ReevaluationRefused, reevaluation_source
from db.models import Run
from db.queue import RunNotFound, enqueue
from db.settings import Settings
from worker.cli.options import add_set_option
from worker.config import (
    REEVALUATION_TAG,
    parse_override,
    reevaluation_config,
    reevaluation_run_name,
    validation_error_location,
)
from worker.config.algorithms import ALGORITHMS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_id", type=int, metavar="RUN_ID", help="A finished learned run.")
    add_set_option(
        parser,
        help="Change an evaluation setting, e.g. evaluation.action_selection=greedy (repeatable).",
    )
    parser.add_argument(
        "--no-wait", action="store_true", help="Queue it and return (workers execute it)."
    )
    parser.add_argument("--json", action="store_true", help="Print one JSON object (last line).")
    parser.add_argument("--database-url", default=None, help="Default: EMPC_DATABASE_URL.")


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    try:
        overrides = dict(parse_override(item) for item in args.overrides)
    except ValueError as error:
        print(f"empc evaluate: invalid argument: {error}", file=sys.stderr)
        return 2
    settings = Settings()
    engine = make_engine(args.database_url or settings.resolved_database_url)
    try:
        upgrade_to_head(engine)
        try:
            with read_session(engine) as session:
                run = session.get(Run, args.run_id)
                if run is None:
                    raise RunNotFound(args.run_id)
                spec = ALGORITHMS.get(run.algorithm)
                source_config, checkpoints = reevaluation_source(
                    session, run, settings.data_dir, learned=spec is not None and spec.learned
                )
            config = reevaluation_config(
                source_config, overrides, source_run_id=args.run_id, checkpoints=checkpoints
            )
        except (ReevaluationRefused, RunNotFound) as error:
            print(f"empc evaluate: {error}", file=sys.stderr)
            return 2
        except ValidationError as error:
            where, message = validation_error_location(error)
            print(f"empc evaluate: invalid argument: {where}: {message}", file=sys.stderr)
            return 2
        except ValueError as error:
            print(f"empc evaluate: invalid argument: {error}", file=sys.stderr)
            return 2
        run_id = enqueue(
            engine,
            config.model_dump(mode="json"),
            name=reevaluation_run_name(args.run_id, overrides),
            tags=(REEVALUATION_TAG,),
            source_run_id=args.run_id,
        )
        print(f"queued re-evaluation run {run_id} of run {args.run_id}", file=sys.stderr)
        if args.no_wait:
            return 0
        return _execute(engine, settings, run_id, args.json)
    finally:
        engine.dispose()


def _execute(engine: Any, settings: Settings, run_id: int, as_json: bool) -> int:
    from worker.runner.worker_loop import Worker

    worker = Worker(engine, settings, run_ids=[run_id], exit_when_idle=True)
    worker.install_signal_handlers()
    worker.run()
    with read_session(engine) as session:
        run = session.get(Run, run_id)
        assert run is not None
        status, summary, evaluation, error = run.status, run.summary, run.evaluation, run.error
    if status != "succeeded" or summary is None:
        print(f"empc evaluate: run {run_id} ended {status}: {error or ''}", file=sys.stderr)
        return 1
    output: dict[str, Any] = {key: value for key, value in summary.items() if value is not None}
    output["run_id"] = run_id
    output["action_selection"] = (evaluation or {}).get("action_selection")
    output["evaluation"] = evaluation
    if as_json:
        print(json.dumps(output))
    else:
        for key, value in output.items():
            if key != "evaluation":
                print(f"  {key}  {value}")
    return 0

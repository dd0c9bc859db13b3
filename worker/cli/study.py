"""``empc study``: start a hyperparameter study, show, list and stop studies (docs/studies.md).

    empc study create --algorithm ddqn --rho-c 0.01 --n-trials 20 --set total_steps=20000 \\
        --space '{"learning_rate": {"low": 1e-5, "high": 1e-2}, "gamma": {}}'
    empc study show 3 [--json]
    empc study list
    empc study stop 3

``create`` writes the study to the database (``EMPC_DATABASE_URL``) and queues its first
trials; ``empc worker`` processes (or ``empc serve``) run them and ask the rest.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from pydantic import ValidationError

from db import studies
from db.engine import make_engine, read_session, upgrade_to_head
from db.settings import Settings
from worker.config import parse_override
from worker.config.study import SAMPLERS, StudyRequest, resolve_study, trial_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--database-url", default=None, help="Default: EMPC_DATABASE_URL.")
    commands = parser.add_subparsers(dest="study_command", metavar="ACTION", required=True)
    create = commands.add_parser("create", help="Start a study (its first trials are queued).")
    create.add_argument("--algorithm", required=True, help="A learned algorithm.")
    create.add_argument("--rho-c", type=float, default=0.01)
    create.add_argument("--name", default=None)
    create.add_argument("--seed", type=int, default=0, help="First seed of each trial's runs.")
    create.add_argument("--n-trials", type=int, default=20)
    create.add_argument("--parallel-trials", type=int, default=4)
    create.add_argument("--seeds-per-trial", type=int, default=1)
    create.add_argument("--sampler", choices=SAMPLERS, default="tpe")
    create.add_argument("--sampler-seed", type=int, default=None)
    create.add_argument("--pruner", choices=("median", "none"), default="median")
    create.add_argument("--pruner-startup-trials", type=int, default=5)
    create.add_argument("--pruner-warmup-steps", type=int, default=0)
    create.add_argument(
        "--space",
        default=None,
        help='Search space JSON: {"name": {"low", "high", "log"} or {"choices": [...]}, ...}; '
        "default: every searchable hyperparameter over the algorithm's bounds.",
    )
    create.add_argument(
        "--hyperparameters", default=None, help="Fixed hyperparameters as JSON (not searched)."
    )
    create.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="Fixed RunConfig field of every run (dotted key, repeatable).",
    )
    create.add_argument("--tag", action="append", default=[], dest="tags")
    create.add_argument("--json", action="store_true", help="Print the study as JSON.")
    show = commands.add_parser("show", help="A study's trials, best parameters and best run.")
    show.add_argument("study_id", type=int)
    show.add_argument("--json", action="store_true")
    commands.add_parser("list", help="Every study, newest first.")
    stop = commands.add_parser("stop", help="Ask no more trials; cancel the unfinished ones.")
    stop.add_argument("study_id", type=int)


def _nested(overrides: dict[str, Any]) -> dict[str, Any]:
    from worker.config import apply_overrides

    return apply_overrides({}, overrides)


def _request(args: argparse.Namespace) -> dict[str, Any]:
    overrides = dict(parse_override(item) for item in args.set)
    body: dict[str, Any] = {
        "name": args.name,
        "algorithm": args.algorithm,
        "rho_c": args.rho_c,
        "seed": args.seed,
        "config": _nested(overrides),
        "n_trials": args.n_trials,
        "parallel_trials": args.parallel_trials,
        "seeds_per_trial": args.seeds_per_trial,
        "sampler": args.sampler,
        "sampler_seed": args.sampler_seed,
        "pruner": args.pruner,
        "pruner_startup_trials": args.pruner_startup_trials,
        "pruner_warmup_steps": args.pruner_warmup_steps,
        "tags": args.tags,
    }
    if args.space is not None:
        body["search_space"] = json.loads(args.space)
    if args.hyperparameters is not None:
        body["hyperparameters"] = json.loads(args.hyperparameters)
    return body


def study_json(engine: Any, study_id: int) -> dict[str, Any]:
    """The study as ``GET /api/studies/{id}`` returns it (without importing the API)."""
    with read_session(engine) as session:
        row = studies.get_study(session, study_id)
        views = studies.trial_views(session, row)
        best = studies.best_trial(session, views)
        return {
            "id": row.id,
            "name": row.name,
            "algorithm": row.algorithm,
            "rho_c": row.rho_c,
            "status": row.status,
            "objective": row.objective,
            "n_trials": row.n_trials,
            "trials_asked": row.trials_asked,
            "trial_counts": studies.trial_counts(views),
            "best_value": best.trial.value if best else None,
            "best_trial": best.trial.number if best else None,
            "best_params": dict(best.trial.params) if best else None,
            "best_run_id": best.run_id if best else None,
            "importances": row.importances,
            "trials": [
                {
                    "number": v.trial.number,
                    "state": v.trial.state,
                    "value": v.trial.value,
                    "params": v.trial.params,
                    "pruned_step": v.trial.pruned_step,
                    "run_ids": [run_id for run_id, _, _ in v.runs],
                    "error": v.trial.error,
                }
                for v in views
            ],
        }


def _print_study(data: dict[str, Any]) -> None:
    counts = ", ".join(f"{n} {state}" for state, n in data["trial_counts"].items() if n)
    print(f"study {data['id']}: {data['name']} [{data['status']}]")
    print(f"  {data['algorithm']} rho_c={data['rho_c']:g}, minimising {data['objective']}")
    print(f"  trials: {data['trials_asked']} of {data['n_trials']} asked ({counts or 'none'})")
    for trial in data["trials"]:
        value = "-" if trial["value"] is None else f"{trial['value']:.6g}"
        params = ", ".join(
            f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
            for k, v in trial["params"].items()
        )
        print(
            f"  #{trial['number']:<3} {trial['state']:<9} {value:>12}  runs {trial['run_ids']}  {params}"
        )
    if data["best_params"] is not None:
        print(
            f"best: trial {data['best_trial']} value {data['best_value']:.6g} "
            f"(run {data['best_run_id']})"
        )
        print("  " + json.dumps(data["best_params"]))


def main(args: argparse.Namespace) -> int:
    url = args.database_url or Settings().resolved_database_url
    engine = make_engine(url)
    try:
        upgrade_to_head(engine)
        if args.study_command == "create":
            try:
                plan = resolve_study(StudyRequest.model_validate(_request(args)))
            except json.JSONDecodeError as error:
                print(f"empc study create: --space/--hyperparameters: {error}", file=sys.stderr)
                return 2
            except (ValidationError, ValueError) as error:
                for item in error.errors() if isinstance(error, ValidationError) else []:
                    where = ".".join(str(part) for part in item["loc"])
                    print(f"empc study create: {where}: {item['msg']}", file=sys.stderr)
                if not isinstance(error, ValidationError):
                    print(f"empc study create: {error}", file=sys.stderr)
                return 2
            study_id = studies.create_study(engine, plan.as_dict(), trial_config)
            data = study_json(engine, study_id)
            if args.json:
                print(json.dumps(data))
            else:
                _print_study(data)
            return 0
        if args.study_command == "list":
            with read_session(engine) as session:
                rows, _ = studies.list_studies(session, limit=1000, offset=0)
                for row in rows:
                    print(
                        f"{row.id:>4}  {row.status:<9} {row.algorithm:<14} "
                        f"{row.trials_asked}/{row.n_trials} trials  {row.name}"
                    )
            return 0
        if args.study_command == "stop":
            studies.stop_study(engine, args.study_id)
        data = study_json(engine, args.study_id)
        if getattr(args, "json", False):
            print(json.dumps(data))
        else:
            _print_study(data)
        return 0
    except studies.StudyNotFound as error:
        print(f"empc study: {error}", file=sys.stderr)
        return 1
    finally:
        engine.dispose()
        studies.dispose_storages()

"""``empc run``: train/evaluate one configuration headless and print its metrics.

The config comes from ``--config FILE`` (a RunConfig JSON, the body of ``POST /api/runs``; ``-``
reads stdin) or from ``--algorithm`` and the other options; options given beside ``--config``
override it, and repeatable ``--set dotted.key=value`` items are applied last (the value is read
as JSON where it parses, else as a string). Everything is validated by RunConfig; a bad key or
value is reported naming the field.

Prints a table of the final evaluation, or with ``--json`` one JSON object on the last line of
stdout with the summary keys (``return``, ``cost``, ``A_f``, ``E_mpc``, ``mpc_solves``,
``mpc_time_s``, ``wall_time_s``, the spreads ``cost_std``, ``A_f_std``, ``E_mpc_std``, the
outcome counts ``outcome_ok``, ``outcome_off_path``, ``outcome_left_band``, ``guard_solves``
and, where they apply,
``validation_cost`` and ``best_*``), ``action_selection`` (the resolved greedy or sample) and
``evaluation`` (per model and set aggregates). Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from pydantic import ValidationError

from worker.cli.options import add_set_option
from worker.config import (
    RunConfig,
    apply_overrides,
    parse_override,
    validation_error_location,
)
from worker.config.algorithms import ALGORITHM_NAMES
from worker.config.sink import SUMMARY_KEYS

TABLE_KEYS: tuple[str, ...] = SUMMARY_KEYS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--config",
        default=None,
        metavar="FILE",
        help="RunConfig JSON (the body of POST /api/runs); '-' reads standard input.",
    )
    add_set_option(
        parser,
        help="Override a config field by dotted key, e.g. evaluation.test_starts=50 (repeatable).",
    )
    parser.add_argument(
        "--algorithm", default=None, choices=ALGORITHM_NAMES, help="Trigger policy."
    )
    parser.add_argument("--rho-c", type=float, default=None, help="Trigger cost rho_c (eq. 13).")
    parser.add_argument("--seed", type=int, default=None, help="Seed of everything random.")
    parser.add_argument("--episodes", type=int, default=None, help="Final evaluation episodes.")
    parser.add_argument(
        "--steps",
        type=int,
        default=None,
        help="Training budget in env steps (baselines ignore it).",
    )
    parser.add_argument(
        "--path-period-m",
        type=float,
        default=None,
        help="Period P of the sine path (50 or 100 m); the same as --set scenario.path.period_m=P.",
    )
    parser.add_argument(
        "--observe-steps-since-event",
        action="store_true",
        help="Append steps-since-last-event to the observation (beyond the paper; the same "
        "as --set observation.steps_since_event=true).",
    )
    parser.add_argument(
        "--hyperparameters", default=None, metavar="JSON", help="e.g. '{\"period_steps\": 3}'"
    )
    parser.add_argument("--json", action="store_true", help="Print one JSON object (last line).")


def _read_config_file(path: str) -> dict[str, Any]:
    try:
        text = sys.stdin.read() if path == "-" else open(path, encoding="utf-8").read()  # noqa: SIM115
    except OSError as error:
        raise ValueError(f"config: cannot read {path} ({error.strerror})") from None
    try:
        values = json.loads(text)
    except json.JSONDecodeError as error:
        raise ValueError(f"config: not valid JSON ({error.msg})") from None
    if not isinstance(values, dict):
        raise ValueError("config: must be a JSON object")
    return values


def build_config(args: argparse.Namespace) -> RunConfig:
    """The ``RunConfig`` of the command line (raises ``ValueError`` naming the bad field)."""
    values: dict[str, Any] = _read_config_file(args.config) if args.config else {}
    if args.algorithm is not None:
        values["algorithm"] = args.algorithm
    if "algorithm" not in values:
        raise ValueError("algorithm: give --algorithm or a --config with an algorithm")
    optional = {
        "rho_c": args.rho_c,
        "seed": args.seed,
        "eval_episodes": args.episodes,
        "total_steps": args.steps,
    }
    values.update({key: value for key, value in optional.items() if value is not None})
    if args.path_period_m is not None:
        values = apply_overrides(values, {"scenario.path.period_m": args.path_period_m})
    if args.observe_steps_since_event:
        values["observation"] = {**(values.get("observation") or {}), "steps_since_event": True}
    if args.hyperparameters:
        try:
            values["hyperparameters"] = json.loads(args.hyperparameters)
        except json.JSONDecodeError as error:
            raise ValueError(f"hyperparameters: not valid JSON ({error.msg})") from None
    overrides = dict(parse_override(item) for item in args.overrides)
    values = apply_overrides(values, overrides)
    try:
        return RunConfig.model_validate(values)
    except ValidationError as error:
        where, message = validation_error_location(error)
        raise ValueError(f"{where}: {message}") from None


def format_table(summary: dict[str, float], config: RunConfig) -> str:
    lines = [f"algorithm {config.algorithm}  rho_c {config.rho_c:g}  seed {config.seed}"]
    width = max(len(key) for key in TABLE_KEYS)
    for key in TABLE_KEYS:
        if key in summary:
            lines.append(f"  {key.ljust(width)}  {summary[key]:.6g}")
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    try:
        config = build_config(args)
    except ValueError as error:
        print(f"empc run: invalid argument: {error}", file=sys.stderr)
        return 2
    from worker.runner.console_sink import ConsoleSink
    from worker.runner.plugin_policies import PluginPolicyError
    from worker.runner.training import train

    try:
        with ConsoleSink(f"{config.algorithm} rho_c={config.rho_c:g}") as sink:
            result = train(config, sink)
    except PluginPolicyError as error:  # a plugin's fault, not the command line's: no traceback
        print(f"empc run: {error}", file=sys.stderr)
        return 1
    summary = {key: float(value) for key, value in result.summary.items()}
    if not all(math.isfinite(value) for value in summary.values()):
        print("empc run: the run produced non-finite metrics", file=sys.stderr)
        return 1
    if args.json:
        output: dict[str, Any] = {key: summary[key] for key in TABLE_KEYS if key in summary}
        output["action_selection"] = result.evaluation.get("action_selection")
        output["evaluation"] = result.evaluation
        print(json.dumps(output))
    else:
        print(format_table(summary, config))
        print(f"  action_selection  {result.evaluation.get('action_selection')}")
    return 1 if result.stopped_early else 0

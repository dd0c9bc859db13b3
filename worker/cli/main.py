"""The ``empc`` console script.

Each subcommand lives in its own module (``worker/cli/<name>.py``, but ``migrate`` in
``db.migrate_command`` and ``report`` in ``worker.report``) exposing ``add_arguments(parser)``
and ``main(args) -> int``;
modules are imported only when their subcommand runs, so ``empc --help`` stays fast and
``empc serve`` never imports torch or casadi.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from types import ModuleType

# subcommand -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "serve": ("worker.cli.serve", "Start the REST API and dashboard (with embedded workers)."),
    "worker": ("worker.cli.worker", "Claim queued runs from the database and execute them."),
    "run": ("worker.cli.run", "Train/evaluate one config headless and print its metrics."),
    "evaluate": (
        "worker.cli.evaluate",
        "Re-evaluate a finished learned run's checkpoints under changed evaluation settings.",
    ),
    "reproduce": ("worker.cli.reproduce", "Queue the paper's Table I grid as one sweep."),
    "restore-published": (
        "worker.cli.restore_published",
        "Restore the published results (docs/results: four sweeps, 513 runs) into the database.",
    ),
    "study": ("worker.cli.study", "Hyperparameter studies (Optuna): create, show, list, stop."),
    "migrate": ("db.migrate_command", "Upgrade the database schema to the newest revision."),
    "report": ("worker.report", "Render docs/results.md from a sweep's exported CSVs."),
    "export": ("worker.cli.bundle", "Write finished runs (a sweep, or ids) as one bundle."),
    "import": ("worker.cli.bundle", "Import a bundle written by empc export (ids remapped)."),
}


def _load(module_name: str) -> ModuleType:
    return importlib.import_module(module_name)


def build_parser(load_modules: Sequence[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="empc", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        sub = commands.add_parser(name, help=help_text, description=help_text)
        sub.set_defaults(_module=module_name)
        if load_modules is not None and name in load_modules:
            _load(module_name).add_arguments(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # Only the chosen subcommand's module is imported (and only it adds its arguments).
    chosen = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser([chosen] if chosen in SUBCOMMANDS else [])
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    module = _load(args._module)
    return int(module.main(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())

"""Command-line options shared by several ``empc`` commands."""

from __future__ import annotations

import argparse


def add_set_option(parser: argparse.ArgumentParser, *, help: str) -> None:
    """``--set KEY=VALUE`` (repeatable), collected in ``args.overrides`` as a list of strings.

    Each item is parsed with ``worker.config.parse_override`` (a dotted key, the value read as
    JSON where it parses, else as a string); ``help`` says what the command lets it change.
    """
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=help,
    )

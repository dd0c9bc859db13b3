"""``empc migrate``: upgrade the database schema to the newest Alembic revision."""

from __future__ import annotations

import argparse

from db.engine import database_url_for_display, upgrade_to_head
from db.settings import get_settings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--database-url",
        default=None,
        help="SQLAlchemy URL (default: EMPC_DATABASE_URL or the SQLite file).",
    )


def main(args: argparse.Namespace) -> int:
    url = args.database_url or get_settings().resolved_database_url
    upgrade_to_head(url)
    print(f"schema at head: {database_url_for_display(url)}")
    return 0

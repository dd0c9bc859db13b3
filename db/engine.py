"""Engines and sessions for SQLite (default) and PostgreSQL (psycopg 3), and schema upgrades.

SQLite is tuned for several processes sharing one file: WAL journal (readers never block the
writer), ``synchronous=NORMAL`` (durable at checkpoints, fast commits), foreign keys on and a
``busy_timeout`` so that a writer waits for the lock instead of failing. Write transactions start
with ``BEGIN IMMEDIATE``: the write lock is taken up front, so two writers never deadlock by
upgrading read locks, and a read-then-write inside one transaction (a claim, a fenced write) is
atomic. Read transactions use a plain deferred ``BEGIN`` and never block.

Use ``write_session(engine)`` for anything that writes and ``read_session(engine)`` for queries.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, text
from sqlalchemy.engine import URL, Connection, make_url
from sqlalchemy.orm import Session, sessionmaker
from sqlalchemy.pool import StaticPool

SQLITE_BUSY_TIMEOUT_MS = 30_000
# Execution option that turns a connection's next BEGIN into BEGIN IMMEDIATE on SQLite.
IMMEDIATE_OPTION = "empc_begin_immediate"
# Arbitrary constant key of the PostgreSQL advisory lock that serialises concurrent migrations.
MIGRATION_LOCK_KEY = 724_310_901
MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"


def normalize_url(url: str | URL) -> URL:
    """Parse ``url``; plain ``postgresql://`` / ``postgres://`` URLs get the psycopg 3 driver."""
    if isinstance(url, str) and url.startswith("postgres://"):
        url = "postgresql://" + url[len("postgres://") :]
    parsed = make_url(url)
    if parsed.drivername == "postgresql":
        parsed = parsed.set(drivername="postgresql+psycopg")
    if parsed.get_backend_name() not in {"sqlite", "postgresql"}:
        raise ValueError(
            f"EMPC_DATABASE_URL: unsupported database {parsed.get_backend_name()!r} "
            "(use sqlite:///path or postgresql+psycopg://user@host/db)"
        )
    return parsed


def is_sqlite(engine: Engine) -> bool:
    return engine.dialect.name == "sqlite"


def make_engine(url: str | URL, **kwargs: Any) -> Engine:
    """An engine for ``url`` with this project's connection settings (see module docstring).

    A SQLite file's parent directory is created. ``sqlite://`` (in memory) shares one
    connection across threads so that every session sees the same database.
    """
    parsed = normalize_url(url)
    if parsed.get_backend_name() == "sqlite":
        return _make_sqlite_engine(parsed, **kwargs)
    kwargs.setdefault("pool_pre_ping", True)
    return create_engine(parsed, **kwargs)


def _make_sqlite_engine(url: URL, **kwargs: Any) -> Engine:
    in_memory = url.database in (None, "", ":memory:")
    if not in_memory:
        assert url.database is not None
        Path(url.database).expanduser().parent.mkdir(parents=True, exist_ok=True)
    connect_args = kwargs.pop("connect_args", {})
    connect_args.setdefault("timeout", SQLITE_BUSY_TIMEOUT_MS / 1000)
    connect_args.setdefault("check_same_thread", False)
    if in_memory:
        kwargs.setdefault("poolclass", StaticPool)
    engine = create_engine(url, connect_args=connect_args, **kwargs)

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: sqlite3.Connection, _record: Any) -> None:
        # Let SQLAlchemy (our "begin" hook below) issue BEGIN instead of pysqlite's own logic,
        # which would otherwise start transactions lazily and never as IMMEDIATE.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        if not in_memory:
            cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Connection) -> None:
        immediate = connection.get_execution_options().get(IMMEDIATE_OPTION, False)
        connection.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")

    return engine


def writer(engine: Engine) -> Engine:
    """The same engine (same pool) whose transactions take SQLite's write lock at BEGIN."""
    return engine.execution_options(**{IMMEDIATE_OPTION: True})


def make_session_factory(engine: Engine, *, write: bool = False) -> sessionmaker[Session]:
    """A ``sessionmaker`` bound to ``engine``; ``write=True`` makes BEGIN IMMEDIATE sessions."""
    bind = writer(engine) if write else engine
    return sessionmaker(bind=bind, expire_on_commit=False)


@contextmanager
def read_session(engine: Engine) -> Iterator[Session]:
    """A session for queries; rolled back (nothing to commit) when the block ends."""
    with Session(engine, expire_on_commit=False) as session:
        yield session


@contextmanager
def write_session(engine: Engine) -> Iterator[Session]:
    """A session whose transaction holds the write lock; commits on success, rolls back on error."""
    with Session(writer(engine), expire_on_commit=False) as session, session.begin():
        yield session


def upgrade_to_head(target: Engine | str | URL) -> None:
    """Upgrade the schema to the newest Alembic revision; safe when processes race to do it.

    SQLite: the whole upgrade runs in one BEGIN IMMEDIATE transaction (SQLite's DDL is
    transactional), so a second process waits and then finds the schema at head.
    PostgreSQL: a transaction-level advisory lock serialises concurrent upgrades.
    """
    upgrade_to(target, "head")


def upgrade_to(target: Engine | str | URL, revision: str) -> None:
    """Upgrade the schema to ``revision`` ("head", "0002", ...), as ``upgrade_to_head`` does.

    Tests use it to build a database of an older revision and migrate it.
    """
    from alembic import command
    from alembic.config import Config

    engine = target if isinstance(target, Engine) else make_engine(target)
    try:
        config = Config()
        config.set_main_option("script_location", str(MIGRATIONS_DIR))
        with writer(engine).connect() as connection, connection.begin():
            if connection.dialect.name == "postgresql":
                connection.execute(
                    text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK_KEY}
                )
            config.attributes["connection"] = connection
            command.upgrade(config, revision)
    finally:
        if engine is not target:
            engine.dispose()


def database_url_for_display(url: str | URL) -> str:
    """``url`` with its password hidden, for logs."""
    return normalize_url(url).render_as_string(hide_password=True)

"""Fixtures of the study tests: the store tests' databases (SQLite file, throwaway PostgreSQL
cluster) and real ``empc worker`` processes, re-used from ``tests.store.conftest``."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from db import studies
from tests.store.conftest import db_url, engine, postgres_cluster, workers

__all__ = ["db_url", "engine", "postgres_cluster", "workers"]

DOUBLE = "tests.studies.doubles:quadratic"


@pytest.fixture(autouse=True)
def _fresh_optuna_storages() -> Iterator[None]:
    """Every test's database is new: forget this process's Optuna connections after it."""
    yield
    studies.dispose_storages()

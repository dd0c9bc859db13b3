"""The code stays ruff- and mypy-clean: a lint regression fails CI like any other test."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests import lint

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("name", list(lint.PYTHON_CHECKS))
def test_tool_reports_no_problem(name: str) -> None:
    """The Python checks of ``make lint`` (tests/lint.py)."""
    found = lint.problem(lint.python_command(name))
    assert found is None, found


def _backticked_paths(text: str) -> set[str]:
    """Repository paths quoted in ``text``: `a/b.py`, `docs/x.md`, `bench/` (not code or URLs)."""
    found = set()
    for quoted in re.findall(r"`([^`\s]+)`", text):
        path = quoted.rstrip("/")
        top = path.split("/")[0]
        if (
            top in {"worker", "db", "backend", "frontend", "bench", "docs", "tests"}
            and "*" not in path
        ):
            found.add(path)
    return found


def test_code_map_names_only_files_that_exist() -> None:
    text = (ROOT / "docs" / "contributing.md").read_text()
    paths = _backticked_paths(text)
    assert len(paths) > 30, "the code map names the project's files"
    missing = sorted(p for p in paths if not (ROOT / p).exists())
    assert not missing, f"docs/contributing.md names paths that do not exist: {missing}"


def test_make_bench_runs_scripts_that_exist() -> None:
    makefile = (ROOT / "Makefile").read_text()
    scripts = re.findall(r"(bench/[\w/]+\.py)", makefile)
    assert scripts, "make bench runs the benchmark scripts"
    missing = [s for s in scripts if not (ROOT / s).exists()]
    assert not missing, f"Makefile runs benchmark scripts that do not exist: {missing}"

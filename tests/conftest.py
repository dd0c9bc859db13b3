"""Suite-wide settings: run-process priority and the order files are handed to xdist processes.

`make test` runs the files in two pytest-xdist processes on a 2-core machine. A run process at
the product's default niceness (10) would get about a tenth of a core beside the other process's
tests, so tests waiting for a run would wait ten times longer: tests run them at niceness 0
unless a test sets ``EMPC_WORKER_RUN_NICE`` itself (tests/store/test_worker_priority.py).
"""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("EMPC_WORKER_RUN_NICE", "0")

# The longest files, longest first (measured with --durations): handed out before the rest so
# that no long file starts last and leaves the other process idle at the end. Their tests are
# marked ``slow`` here, so that ``make test-quick`` (-m "not slow and not browser") leaves them out.
LONGEST_FILES = (
    "tests/reproduce/test_reproduce_short.py",
    "tests/api/test_openapi_property.py",
    "tests/browser/test_dashboard.py",
    "tests/store/test_ray_executor.py",
    "tests/empc/test_scenarios.py",
    "tests/test_code_quality.py",
    "tests/agents/test_queued_learned_runs.py",
    "tests/store/test_worker_reliability.py",
    "tests/store/test_bundles.py",
    "tests/plugins/test_trigger_plugins.py",
    "tests/agents/test_agents_slow_learning.py",
    "tests/browser/test_console_quiet.py",
    "tests/studies/test_workers.py",
)


def _file_rank(item: pytest.Item) -> int:
    path = item.path.relative_to(item.config.rootpath).as_posix()
    return LONGEST_FILES.index(path) if path in LONGEST_FILES else len(LONGEST_FILES)


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Longest files first, marked slow; every other file keeps its place (a stable sort)."""
    for item in items:
        if _file_rank(item) < len(LONGEST_FILES):
            item.add_marker(pytest.mark.slow)
    items.sort(key=_file_rank)

"""tests/conftest.py marks the longest files slow, so that `make test-quick` leaves them out."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.conftest import LONGEST_FILES

ROOT = Path(__file__).resolve().parents[1]


def _collected(*arguments: str) -> set[str]:
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:randomly", *arguments],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    return {line.split("::", 1)[0] for line in done.stdout.splitlines() if "::" in line}


def test_the_longest_files_are_slow_and_left_out_of_the_quick_pass() -> None:
    files = [ROOT / path for path in LONGEST_FILES]
    assert all(path.exists() for path in files)
    slow = "tests/test_code_quality.py"  # a long file that is quick to collect
    assert slow in LONGEST_FILES and "tests/test_makefile.py" not in LONGEST_FILES
    chosen = [slow, "tests/test_makefile.py"]
    assert _collected(*chosen) == set(chosen)
    assert _collected("-m", "not slow", *chosen) == {"tests/test_makefile.py"}

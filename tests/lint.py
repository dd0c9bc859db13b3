"""The lint checks, defined once: ``make lint`` runs this module (``python -m tests.lint``), and
tests/test_code_quality.py and tests/test_frontend_lint.py run the same checks, one test each.

A check is a command run at the repository root; it passes when it exits 0 and, for Biome, when
its output has no "Found N ..." line (info-level findings exit 0 too) and names checked files.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 600
# Python tools, run with the interpreter of the project's venv (``python -m <tool>``).
PYTHON_CHECKS: dict[str, list[str]] = {
    "ruff-check": ["ruff", "check", "."],
    "ruff-format": ["ruff", "format", "--check", "."],
    "mypy": ["mypy", "."],  # the whole tree, tests and benchmarks included
}
BIOME_CHECK = [
    "npx",
    "--no-install",
    "biome",
    "ci",
    "--error-on-warnings",
    "--colors=off",
    "frontend",
]


def python_command(name: str) -> list[str]:
    return [sys.executable, "-m", *PYTHON_CHECKS[name]]


NODE_MISSING = "node is not installed (apt-get install nodejs npm); then `npm ci`"
BIOME_MISSING = "Biome is not installed: run `npm ci` (`make install` does)"


def node_missing() -> bool:
    return shutil.which("node") is None or shutil.which("npx") is None


def biome_installed() -> bool:
    return (ROOT / "node_modules" / ".bin" / "biome").exists()


def problem(command: list[str]) -> str | None:
    """Run ``command`` at the root: None when it passes, else what it reported."""
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=TIMEOUT_S)
    output = f"{done.stdout}\n{done.stderr}"
    shown = " ".join(command)
    if done.returncode != 0:
        return f"{shown} (exit {done.returncode}):\n{output}"
    if command == BIOME_CHECK:
        findings = re.findall(r"^Found \d+ \w+\.$", output, flags=re.MULTILINE)
        if findings:
            return f"{shown}: {', '.join(findings)}\n{output}"
        if not re.search(r"Checked [1-9]\d* files?", output):
            return f"{shown}: Biome checked no file:\n{output}"
    return None


def main() -> int:
    failed = 0
    commands = [python_command(name) for name in PYTHON_CHECKS]
    for command in [*commands, BIOME_CHECK]:
        print(" ".join(command), flush=True)
        found = None
        if command == BIOME_CHECK and (node_missing() or not biome_installed()):
            found = NODE_MISSING if node_missing() else BIOME_MISSING
        found = found or problem(command)
        if found:
            print(found, file=sys.stderr)
            failed += 1
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""The frontend stays Biome-clean: formatted, lint-free, imports sorted (biome.jsonc).

``biome ci`` checks without writing. Warnings fail too (``--error-on-warnings``), and so does
any info-level finding: the summary line "Found N ..." appears only when there is one. Biome is
the exact version of package-lock.json, installed by ``npm ci`` (``make install``); the test
skips where node is missing, unless ``CI`` is set. To fix what it reports:
``npx biome check --write frontend``.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMMAND = ["npx", "--no-install", "biome", "ci", "--error-on-warnings", "--colors=off", "frontend"]


def test_biome_reports_no_finding_in_the_frontend() -> None:
    if shutil.which("node") is None or shutil.which("npx") is None:
        if os.environ.get("CI"):
            pytest.fail("node/npx is missing and CI is set: the frontend lint must run in CI")
        pytest.skip("node is not installed (apt-get install nodejs npm); then `npm ci`")
    if not (ROOT / "node_modules" / ".bin" / "biome").exists():
        pytest.fail("Biome is not installed: run `npm ci` (`make install` does)")
    done = subprocess.run(COMMAND, cwd=ROOT, capture_output=True, text=True, timeout=300)
    output = f"{done.stdout}\n{done.stderr}"
    assert done.returncode == 0, f"{' '.join(COMMAND)} (exit {done.returncode}):\n{output}"
    findings = re.findall(r"^Found \d+ \w+\.$", output, flags=re.MULTILINE)
    assert not findings, f"{' '.join(COMMAND)}: {', '.join(findings)}\n{output}"
    assert re.search(r"Checked [1-9]\d* files?", output), f"Biome checked no file:\n{output}"

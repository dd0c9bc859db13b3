"""The frontend stays Biome-clean: formatted, lint-free, imports sorted (biome.jsonc).

``biome ci`` checks without writing. Warnings fail too (``--error-on-warnings``), and so does
any info-level finding: the summary line "Found N ..." appears only when there is one. Biome is
the exact version of package-lock.json, installed by ``npm ci`` (``make install``); the test
skips where node is missing, unless ``CI`` is set. To fix what it reports:
``npx biome check --write frontend``.
"""

from __future__ import annotations

import os

import pytest

from tests import lint


def test_biome_reports_no_finding_in_the_frontend() -> None:
    """The Biome check of ``make lint`` (tests/lint.py)."""
    if lint.node_missing():
        if os.environ.get("CI"):
            pytest.fail("node/npx is missing and CI is set: the frontend lint must run in CI")
        pytest.skip(lint.NODE_MISSING)
    if not lint.biome_installed():
        pytest.fail(lint.BIOME_MISSING)
    found = lint.problem(lint.BIOME_CHECK)
    assert found is None, found

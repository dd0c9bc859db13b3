"""Fixtures of the browser tests: a real ``empc serve`` process and Debian's chromium.

One shared server (with one embedded worker, SQLite in a temporary directory) and one browser
per module; ``idle_server`` is a fresh server of a test's own, with an empty database and no
worker. Screenshots of every view go to ``test-artifacts/screenshots`` (override with
``EMPC_SCREENSHOT_DIR``); the folder is printed at the end of the run. The page a test leaves is
scanned with axe-core (``browser_helpers.axe_violations``): a serious or critical violation fails
the test. Tracked files are never
written: only with ``EMPC_README_SCREENSHOT_DIR`` set (``make screenshots`` sets it to
``docs/screenshots``) are the README's screenshots copied there too. Relative paths are taken
from the repository root.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, ViewportSize, sync_playwright

from tests.browser.browser_helpers import axe_violations
from tests.browser.server_process import (
    CHROMIUM_PATH,
    ROOT,
    ServerProcess,
    require_chromium,
    start_server,
)

# Flags for a container without a sandbox, network or GPU (CI runs as root in one).
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-quic",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
]
VIEWPORT: ViewportSize = {"width": 1400, "height": 900}


def _directory_from_env(name: str) -> Path | None:
    value = os.environ.get(name)
    return ROOT / value if value else None  # an absolute value stays as it is


SCREENSHOT_DIR = (
    _directory_from_env("EMPC_SCREENSHOT_DIR") or ROOT / "test-artifacts" / "screenshots"
)
README_SCREENSHOT_DIR = _directory_from_env("EMPC_README_SCREENSHOT_DIR")
# The README's pictures; the tests taking them carry the `readme_screenshots` marker.
README_SCREENSHOTS = ("run-detail.png", "compare.png")

_screenshots_taken: list[Path] = []


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers",
        "readme_screenshots: takes a README screenshot (run by `make screenshots`)",
    )


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    yield from start_server(tmp_path_factory)


@pytest.fixture
def idle_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    """A server of this test's own: empty database, no worker (submitted runs stay queued)."""
    yield from start_server(tmp_path_factory, workers=0)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    require_chromium()
    with sync_playwright() as playwright:
        instance = playwright.chromium.launch(
            executable_path=str(CHROMIUM_PATH), headless=True, args=CHROMIUM_ARGS
        )
        try:
            yield instance
        finally:
            instance.close()


@pytest.fixture
def page(browser: Browser) -> Iterator[Page]:
    """A fresh browser context per test (its own localStorage), with page errors collected."""
    context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
    context.set_default_timeout(15_000)
    # A first page load parses plotly.js (4 MB); beside the other test process on 2 cores it can
    # take longer than the 15 s an action gets.
    context.set_default_navigation_timeout(60_000)
    new_page = context.new_page()
    errors: list[str] = []
    new_page.on("pageerror", lambda error: errors.append(str(error)))
    violations: list[str] = []
    try:
        yield new_page
        # Every page a test leaves is scanned with axe-core: no serious or critical violation.
        if not new_page.is_closed() and new_page.url.startswith("http://127.0.0.1"):
            violations = axe_violations(new_page)
    finally:
        context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"
    assert not violations, f"axe-core violations on {new_page.url}: {violations}"


Screenshot = Callable[[Page, str], Path]


@pytest.fixture
def screenshot() -> Screenshot:
    """screenshot(page, "runs.png"): a full-page PNG in the artifacts folder."""

    def take(target_page: Page, name: str) -> Path:
        SCREENSHOT_DIR.mkdir(parents=True, exist_ok=True)
        path = SCREENSHOT_DIR / name
        target_page.screenshot(path=str(path), full_page=True)
        _screenshots_taken.append(path)
        if README_SCREENSHOT_DIR is not None and name in README_SCREENSHOTS:
            README_SCREENSHOT_DIR.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, README_SCREENSHOT_DIR / name)
        return path

    return take


def pytest_terminal_summary(
    terminalreporter: pytest.TerminalReporter, exitstatus: int, config: pytest.Config
) -> None:
    if _screenshots_taken:
        terminalreporter.write_sep("-", "browser screenshots")
        terminalreporter.write_line(f"{len(_screenshots_taken)} screenshots in {SCREENSHOT_DIR}")
        for path in _screenshots_taken:
            terminalreporter.write_line(f"  {path.name}")
        if README_SCREENSHOT_DIR is not None:
            copied = sorted({p.name for p in _screenshots_taken} & set(README_SCREENSHOTS))
            terminalreporter.write_line(
                f"README screenshots copied to {README_SCREENSHOT_DIR}: {', '.join(copied) or 'none'}"
            )

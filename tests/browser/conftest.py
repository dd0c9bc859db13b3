"""Fixtures of the browser tests: a real ``empc serve`` process and Debian's chromium.

One server (with one embedded worker, SQLite in a temporary directory) and one browser per
module. Screenshots of every view go to ``test-artifacts/screenshots`` (override with
``EMPC_SCREENSHOT_DIR``); the folder is printed at the end of the run, and the run-detail and
compare screenshots are copied to ``docs/screenshots`` for the README.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, ViewportSize, sync_playwright

from tests.browser.server_process import (
    CHROMIUM_PATH,
    ROOT,
    ServerProcess,
    require_chromium,
    start_server,
)

# Flags for a sandbox-less container without network or GPU (DEVELOPERS.md).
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
SCREENSHOT_DIR = Path(
    os.environ.get("EMPC_SCREENSHOT_DIR", ROOT / "test-artifacts" / "screenshots")
)
DOCS_SCREENSHOT_DIR = ROOT / "docs" / "screenshots"
README_SCREENSHOTS = ("run-detail.png", "compare.png")

_screenshots_taken: list[Path] = []


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    yield from start_server(tmp_path_factory)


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
def page(browser: Browser, server: ServerProcess) -> Iterator[Page]:
    """A fresh browser context per test (its own localStorage), with page errors collected."""
    context = browser.new_context(viewport=VIEWPORT, accept_downloads=True)
    context.set_default_timeout(15_000)
    new_page = context.new_page()
    errors: list[str] = []
    new_page.on("pageerror", lambda error: errors.append(str(error)))
    try:
        yield new_page
    finally:
        context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


Screenshot = Callable[[Page, str], Path]


@pytest.fixture
def screenshot() -> Screenshot:
    """screenshot(page, "runs.png"): a full-page PNG in the artifacts folder."""

    def take(target_page: Page, name: str) -> Path:
        SCREENSHOT_DIR.mkdir(parents=True, exist_ok=True)
        path = SCREENSHOT_DIR / name
        target_page.screenshot(path=str(path), full_page=True)
        _screenshots_taken.append(path)
        if name in README_SCREENSHOTS:
            DOCS_SCREENSHOT_DIR.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(path, DOCS_SCREENSHOT_DIR / name)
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

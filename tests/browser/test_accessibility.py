"""Every page of the dashboard scanned with axe-core (npm, pinned in package.json): no serious or
critical violation. And the layouts: no sideways scroll on a phone (390 px), every row action of
the runs table visible on a laptop (1366 px)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from playwright.sync_api import Browser, Page, expect

from tests.browser.browser_helpers import axe_violations, submit_run, wait_for_run
from tests.browser.server_process import ServerProcess

pytestmark = [pytest.mark.browser, pytest.mark.timeout(240)]

SHORT = {"scenario": {"episode_duration_s": 4.0}}
STUDY = {
    "name": "scanned study",
    "algorithm": "ddqn",
    "n_trials": 2,
    "sampler": "random",
    "sampler_seed": 1,
    "config": {"total_steps": 300, "scenario": {"episode_duration_s": 4.0}},
    "search_space": {"learning_rate": {"low": 1e-4, "high": 1e-2}},
}


@pytest.fixture(scope="module")
def finished_runs(server: ServerProcess) -> list[dict[str, Any]]:
    """A baseline and a calibrated baseline, finished."""
    bodies = [
        {"algorithm": "always", "name": "always, a long name that the table has to fit", **SHORT},
        {
            "algorithm": "periodic",
            "hyperparameters": {"period_steps": 2},
            "tags": ["scan"],
            **SHORT,
        },
    ]
    runs = [submit_run(server.base_url, body) for body in bodies]
    return [wait_for_run(server.base_url, run["id"], {"succeeded"}) for run in runs]


def page_urls(runs: list[dict[str, Any]], study_id: int) -> list[str]:
    first, second = (run["id"] for run in runs)
    return [
        "#/runs",
        f"#/runs/{first}",
        "#/new",
        "#/new?mode=sweep",
        "#/new?preset=table1",
        f"#/compare?ids={first},{second}",
        "#/studies",
        f"#/studies/{study_id}",
        "#/nowhere",
    ]


@pytest.fixture(scope="module")
def study_id(server: ServerProcess) -> Iterator[int]:
    response = httpx.post(f"{server.base_url}/api/studies", json=STUDY, timeout=30.0)
    assert response.status_code == 201, response.text
    study = response.json()
    yield study["id"]
    httpx.post(f"{server.base_url}/api/studies/{study['id']}/stop", timeout=10.0)


def settle(page: Page) -> None:
    """Wait until the view has replaced its "Loading…" placeholder."""
    page.wait_for_load_state("networkidle")
    expect(page.locator("#view .loading")).to_have_count(0, timeout=30_000)


def test_no_serious_violation_on_any_page(
    page: Page, server: ServerProcess, finished_runs, study_id
) -> None:
    found: dict[str, list[str]] = {}
    for url in page_urls(finished_runs, study_id):
        page.goto(f"{server.base_url}/{url}")
        settle(page)
        violations = axe_violations(page)
        if violations:
            found[url] = violations
    assert not found, found


def scroll_overflow(page: Page) -> int:
    return int(page.evaluate("() => document.documentElement.scrollWidth - window.innerWidth"))


def test_no_sideways_scroll_on_a_phone(
    browser: Browser, server: ServerProcess, finished_runs, study_id
) -> None:
    context = browser.new_context(viewport={"width": 390, "height": 844})
    context.set_default_navigation_timeout(60_000)
    phone = context.new_page()
    try:
        overflow: dict[str, int] = {}
        for url in page_urls(finished_runs, study_id):
            phone.goto(f"{server.base_url}/{url}")
            settle(phone)
            extra = scroll_overflow(phone)
            if extra > 0:
                overflow[url] = extra
        assert not overflow, f"pages wider than 390 px (extra px): {overflow}"
    finally:
        context.close()


def test_every_row_action_is_visible_on_a_laptop(
    browser: Browser, server: ServerProcess, finished_runs
) -> None:
    context = browser.new_context(viewport={"width": 1366, "height": 768})
    context.set_default_navigation_timeout(60_000)
    laptop = context.new_page()
    try:
        laptop.goto(f"{server.base_url}/#/runs")
        settle(laptop)
        buttons = laptop.locator("#runs-table tbody tr td.actions button")
        expect(buttons.first).to_be_visible()
        clipped = laptop.evaluate(
            """() => {
              const width = document.documentElement.clientWidth;
              return [...document.querySelectorAll('#runs-table tbody td.actions button')]
                .filter((b) => {
                  const box = b.getBoundingClientRect();
                  const wrap = b.closest('.table-wrap').getBoundingClientRect();
                  return box.right > Math.min(width, wrap.right) + 0.5 || box.width < 1;
                })
                .map((b) => `${b.closest('tr').dataset.runId} ${b.textContent}`);
            }"""
        )
        assert not clipped, f"row buttons cut off at 1366 px: {clipped}"
        # Names keep their end in view or on hover: the cell's title holds the whole name.
        name = laptop.locator(f"#runs-table tr[data-run-id='{finished_runs[0]['id']}'] td.name")
        expect(name).to_have_attribute("title", finished_runs[0]["name"])
    finally:
        context.close()


def test_the_scan_catches_the_old_faint_grey(page: Page, server: ServerProcess) -> None:
    """The scan can fail: with the grey the pages had (#8a93a3 on white, 3.09:1) it reports
    color-contrast on the New run form."""
    page.goto(f"{server.base_url}/#/new")
    settle(page)
    assert not any("color-contrast" in v for v in axe_violations(page))
    page.add_style_tag(content=":root { --text-faint: #8a93a3; }")
    assert any(v.startswith("serious color-contrast") for v in axe_violations(page))
    page.reload()  # the page fixture scans the page a test leaves: leave the real colours
    settle(page)

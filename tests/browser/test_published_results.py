"""First start (issue 31, item 1): on a fresh server the runs page's empty state loads the
published results (``POST /api/published-results``) and then lists their runs."""

from __future__ import annotations

import re

import httpx
from playwright.sync_api import expect

# Restoring the 513 runs takes seconds alone; beside other test processes on 2 cores, longer.
RESTORE_TIMEOUT_MS = 120_000


def test_load_the_published_results_from_the_empty_runs_page(page, idle_server, screenshot) -> None:
    page.goto(f"{idle_server.base_url}/")
    expect(page).to_have_url(re.compile(r"#/runs$"))
    empty = page.locator("#runs-empty")
    expect(empty).to_contain_text("No runs yet")
    button = empty.get_by_role("button", name="Load the published results")
    screenshot(page, "runs-empty-published.png")
    button.click()
    expect(page.locator("#published-status")).to_contain_text(
        re.compile(r"Restoring sweep \d of 4")
    )
    # When the restore is done the table lists every run (a poll may show the first sweeps'
    # runs before that), the empty state gone.
    expect(page.get_by_text(re.compile(r"of 513$"))).to_be_visible(timeout=RESTORE_TIMEOUT_MS)
    expect(page.locator("#runs-empty")).to_have_count(0)
    expect(page.locator("table tbody tr")).to_have_count(50)
    screenshot(page, "runs-published.png")
    listed = httpx.get(f"{idle_server.base_url}/api/runs", params={"limit": 1}).json()
    assert listed["total"] == 513
    sweeps = httpx.get(f"{idle_server.base_url}/api/sweeps").json()["items"]
    assert sorted(sweep["id"] for sweep in sweeps) == [1, 2, 3, 4]
    # Issue 31's trap: after the restore the Table I panel resumes the sweep at its 3 seeds (the
    # export's), queueing only its 16 cancelled runs, not 5 seeds' worth of new runs.
    page.goto(f"{idle_server.base_url}/#/new?preset=table1")
    expect(page.locator("#reproduce-seeds")).to_have_value("3")
    expect(page.locator("#submit-reproduce")).to_have_text("Resume: queue 16 runs")

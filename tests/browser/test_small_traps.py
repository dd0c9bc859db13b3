"""The small traps of issue 31, each pinned by a test that fails without its fix: a typed budget
kept across algorithm changes, the Evaluations panel following the run's status, a baseline's
single episode on non-negative axes, the reproduce panel's button with invalid seeds and its
seed default from the existing sweep, metrics with the same decimals, the method markers
explained."""

from __future__ import annotations

import re
from typing import Any

import httpx
import pytest
from playwright.sync_api import Page, expect

from tests.browser.browser_helpers import submit_run, wait_for_plot, wait_for_run
from tests.browser.server_process import ServerProcess
from worker.config.grids import grid_runs

pytestmark = [pytest.mark.browser, pytest.mark.timeout(180)]

SHORT_EPISODE_S = 4.0  # 20 steps of 0.2 s
RUN_TIMEOUT_MS = 90_000
# Long enough to still be running when the test looks; cancelled at the end.
LONG_RUN = {"algorithm": "ddqn", "rho_c": 0.01, "total_steps": 1_000_000}


def cancel(server: ServerProcess, *run_ids: int) -> None:
    for run_id in run_ids:
        httpx.post(f"{server.base_url}/api/runs/{run_id}/cancel", timeout=10.0)


def test_picking_the_algorithm_keeps_a_typed_budget(page: Page, idle_server) -> None:
    page.goto(f"{idle_server.base_url}/#/new")
    steps = page.locator('[id="f-total_steps"]')
    algorithms = {
        a["name"]: a for a in httpx.get(f"{idle_server.base_url}/api/algorithms").json()["items"]
    }
    # Untouched, the budget follows each algorithm's default...
    page.select_option("#f-algorithm", "ddqn")
    expect(steps).to_have_value(str(algorithms["ddqn"]["default_total_steps"]))
    page.select_option("#f-algorithm", "ppo")
    expect(steps).to_have_value(str(algorithms["ppo"]["default_total_steps"]))
    # ...and a value the user typed stays when another algorithm is picked.
    steps.fill("2000")
    page.select_option("#f-algorithm", "ddqn")
    expect(steps).to_have_value("2000")
    page.select_option("#f-algorithm", "sac")
    expect(steps).to_have_value("2000")


def test_the_evaluations_panel_follows_the_run_from_queued_to_running(
    page: Page, server: ServerProcess
) -> None:
    blocker = submit_run(server.base_url, {**LONG_RUN, "name": "holds the worker"})
    wait_for_run(server.base_url, blocker["id"], {"running"})
    waiting = submit_run(server.base_url, {**LONG_RUN, "name": "waits for the worker"})
    try:
        page.goto(f"{server.base_url}/#/runs/{waiting['id']}")
        own = page.locator("#evaluations-table tbody tr").first
        expect(own).to_contain_text("waiting for a worker")
        cancel(server, blocker["id"])  # the worker takes the waiting run next
        expect(page.locator(".page-head .badge")).to_have_attribute(
            "data-status", "running", timeout=RUN_TIMEOUT_MS
        )
        expect(own.locator(".badge")).to_have_attribute("data-status", "running")
        expect(own).not_to_contain_text("waiting for a worker")
    finally:
        cancel(server, blocker["id"], waiting["id"])


AXIS_RANGES_JS = """(selector) => {
  const layout = document.querySelector(selector)._fullLayout;
  return {x: layout.xaxis.range, y: layout.yaxis.range};
}"""


def test_a_baseline_episode_sits_on_non_negative_axes(page: Page, server: ServerProcess) -> None:
    run = submit_run(
        server.base_url,
        {"algorithm": "always", "scenario": {"episode_duration_s": SHORT_EPISODE_S}},
    )
    wait_for_run(server.base_url, run["id"], {"succeeded"})
    page.goto(f"{server.base_url}/#/runs/{run['id']}")
    for selector in ("#plot-train-return", "#plot-train-af", "#plot-train-empc"):
        wait_for_plot(page, selector, 1)
        ranges = page.evaluate(AXIS_RANGES_JS, selector)
        assert ranges["x"][0] >= 0 and ranges["y"][0] >= 0, (selector, ranges)
        # The one point is drawn as a marker, visible (a line of one point is not).
        modes = page.evaluate("(s) => document.querySelector(s).data.map((t) => t.mode)", selector)
        assert "markers" in modes, (selector, modes)


def test_invalid_seeds_leave_no_stale_run_count_on_the_button(page: Page, idle_server) -> None:
    page.goto(f"{idle_server.base_url}/#/new?preset=table1")
    button = page.locator("#submit-reproduce")
    expect(button).to_have_text(f"Queue {len(grid_runs('table1', 'paper', 5))} runs")
    for bad in ("0", "1.5", "1000"):
        page.fill("#reproduce-seeds", bad)
        expect(button).to_be_disabled()
        expect(button).to_have_text("Queue grid")


def test_the_seed_default_follows_the_sweep_that_exists(page: Page, idle_server) -> None:
    body = {"grid": "table1", "budget": "short", "seeds": 1}
    created = httpx.post(f"{idle_server.base_url}/api/reproduce", json=body, timeout=30.0)
    assert created.status_code == 201, created.text
    try:
        page.goto(f"{idle_server.base_url}/#/new?preset=table1")
        page.click('#reproduce-budget [data-budget="short"]')
        # The sweep holds 1 seed: the panel offers to resume it as it is, not to grow it to 5.
        expect(page.locator("#reproduce-seeds")).to_have_value("1")
        expect(page.locator("#submit-reproduce")).to_have_text("Resume (nothing to queue)")
        # A number the user types is theirs.
        page.fill("#reproduce-seeds", "2")
        expect(page.locator("#submit-reproduce")).to_contain_text("Resume: queue")
        expect(page.locator("#reproduce-seeds")).to_have_value("2")
    finally:
        for run_id in created.json()["created"]:
            httpx.post(f"{idle_server.base_url}/api/runs/{run_id}/cancel", timeout=10.0)


def finished(server: ServerProcess, body: dict[str, Any]) -> dict[str, Any]:
    run = submit_run(server.base_url, body)
    return wait_for_run(server.base_url, run["id"], {"succeeded"})


def test_metrics_share_their_decimals_and_markers_are_explained(
    page: Page, server: ServerProcess
) -> None:
    scenario = {"episode_duration_s": SHORT_EPISODE_S}
    always = finished(server, {"algorithm": "always", "scenario": scenario})  # A_f is exactly 1
    scored = finished(
        server,
        {
            "algorithm": "periodic",
            "scenario": scenario,
            "hyperparameters": {"period_steps": 2},  # A_f 0.5
            "evaluation": {"validation_starts": 1, "test_starts": 2},
        },
    )
    assert always["summary"]["A_f"] == 1
    page.goto(f"{server.base_url}/#/compare?ids={always['id']},{scored['id']}")
    rows = page.locator("#compare-runs tbody tr")
    a_f = [rows.nth(i).locator("td").nth(7).inner_text() for i in range(2)]
    assert a_f[0] == "1.000", a_f
    assert len(a_f[1].split(".")[1]) == 3, a_f
    # The evaluation protocol marker of the scored run's column is explained under the matrix.
    page.uncheck("#best-variant")
    column = page.locator("#table-one-matrix thead th[data-method*='v1t2']")
    expect(column).to_have_count(1)
    expect(column).to_have_attribute(
        "title",
        re.compile("v1t2: 1 validation start picks the best checkpoint; scored on 2 test starts"),
    )
    expect(page.locator("#marker-legend")).to_contain_text(
        "v1t2: 1 validation start picks the best checkpoint; scored on 2 test starts"
    )
    expect(page.locator("#marker-legend")).to_contain_text("k2: a trigger at least every 2 steps")

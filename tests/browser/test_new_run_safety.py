"""The New-run form's "Observation and guard" section: safe eMPC settings through the browser."""

from __future__ import annotations

import re

import httpx
from playwright.sync_api import expect

GUARD_STEPS = 4  # a solve forced once the plan is this old
PERIOD_STEPS = 60  # longer than the episode: without the guard the plan would run out
EPISODE_S = 4.0  # 20 steps of 0.2 s
RUN_DONE_TIMEOUT_MS = 90_000


def test_guarded_periodic_run_from_the_form_reports_forced_solves(page, server) -> None:
    page.goto(f"{server.base_url}/#/new")
    page.select_option("#f-algorithm", "periodic")
    page.fill('[id="f-hyperparameters.periodic.period_steps"]', str(PERIOD_STEPS))
    page.click("#advanced-scenario > summary")
    page.fill('[id="f-scenario.episode_duration_s"]', str(EPISODE_S))
    section = page.locator("#advanced-safety")
    expect(section.locator("summary")).to_contain_text("guard")
    section.locator("summary").click()
    page.fill('[id="f-guard.max_steps_since_event"]', str(GUARD_STEPS))
    page.select_option('[id="f-observation.kind"]', "features")
    with page.expect_response(
        lambda r: r.url.endswith("/api/runs") and r.request.method == "POST"
    ) as response:
        page.click("#submit-run")
    assert response.value.status == 201, response.value.text()
    sent = response.value.request.post_data_json
    assert sent["guard"] == {"max_steps_since_event": GUARD_STEPS}
    assert sent["observation"] == {"kind": "features"}

    page.wait_for_url(re.compile(r"#/runs/\d+$"))
    run_id = int(page.url.rsplit("/", 1)[1])
    expect(page.locator(".page-head .badge")).to_have_attribute(
        "data-status", "succeeded", timeout=RUN_DONE_TIMEOUT_MS
    )
    run = httpx.get(f"{server.base_url}/api/runs/{run_id}").json()
    assert run["config"]["guard"]["max_steps_since_event"] == GUARD_STEPS
    steps = round(EPISODE_S / run["config"]["scenario"]["dt_s"])
    # Solves at step 0 and then every GUARD_STEPS steps, every one after step 0 forced.
    assert run["summary"]["guard_solves"] > 0
    assert run["summary"]["A_f"] >= (steps // GUARD_STEPS) / steps
    assert run["summary"]["outcome_left_band"] == 0

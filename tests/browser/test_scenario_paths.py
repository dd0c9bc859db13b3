"""Scenario paths in the browser: the New run form's path kinds, and the lane change plotted.

The form shows ``scenario.path.kind`` and only the selected kind's fields and sends
``scenario.path`` as ``{"kind", <that kind's fields>}``; the run page's path plot draws the
reference the env recorded (``l_y_ref`` at the car's l_x), so a double lane change (ISO 3888-1,
offset 3.5 m from l_x = 20 m) shows as 0, up to 3.5 m and back to 0.
"""

from __future__ import annotations

import re
from typing import Any

import httpx
import pytest
from playwright.sync_api import Page, expect

from tests.browser.browser_helpers import click_submit_run, submit_run, wait_for_plot, wait_for_run
from tests.browser.server_process import ServerProcess
from worker.config.paths import ISO_3888_1_LATERAL_OFFSET_M, ISO_3888_1_SECTION_LENGTHS_M

pytestmark = [pytest.mark.browser, pytest.mark.timeout(240)]

RUN_DONE_TIMEOUT_MS = 180_000
LANE_CHANGE_START_M = 20.0  # the kind's default start
# The default episode, 20 s: the MPC slows the car from 10 m/s to about 6.5 m/s, so it ends near
# l_x = 135 m, past the lane change's exit lane (from 95 m after its start); 14 s end near 98 m.
EPISODE_S = 20.0
SECTION_1, SECTION_2, SECTION_3, SECTION_4, _ = ISO_3888_1_SECTION_LENGTHS_M
SIDE_LANE_FROM_M = LANE_CHANGE_START_M + SECTION_1 + SECTION_2
SIDE_LANE_TO_M = SIDE_LANE_FROM_M + SECTION_3
EXIT_LANE_FROM_M = SIDE_LANE_TO_M + SECTION_4
NEAR_M = 0.05  # "about" for the straight lanes of the reference
SINE_FIELDS = ("scenario.path.amplitude_m", "scenario.path.period_m")
LANE_CHANGE_FIELDS = ("scenario.path.start_m", "scenario.path.lateral_offset_m")
OTHER_KINDS_FIELDS = (
    "scenario.path.radius_m",
    "scenario.path.turn_angle_deg",
    "scenario.path.direction",
    "scenario.path.points",
)
# The ddqn run: the smallest budget the other browser tests train with (test_dashboard's
# CHECKPOINT_RUN), and a guard that solves at least every other step, so the briefly trained
# policy cannot leave the path before the lane change is over (a diverged episode ends early).
DDQN_LANE_CHANGE_RUN: dict[str, Any] = {
    "algorithm": "ddqn",
    "rho_c": 0.001,
    "total_steps": 300,
    "scenario": {"path": {"kind": "double_lane_change"}},
    "guard": {"max_steps_since_event": 2},
    "hyperparameters": {"hidden_sizes": [16], "learning_starts": 50},
    "name": "ddqn lane change",
}

# The path plot's "reference" trace, as plotly holds it.
REFERENCE_JS = """() => {
  const el = document.querySelector('#plot-path');
  const trace = el && Array.isArray(el.data) ? el.data.find((t) => t.name === 'reference') : null;
  return trace ? {x: Array.from(trace.x), y: Array.from(trace.y)} : null;
}"""


def field(page: Page, name: str) -> Any:
    return page.locator(f'[data-field="{name}"]')


def settings_row(page: Page, key: str) -> Any:
    """The value cell of the run's settings table row ``key``."""
    row = page.locator("table.kv tr").filter(
        has=page.locator("td:first-child", has_text=re.compile(rf"^{re.escape(key)}$"))
    )
    return row.locator("td").nth(1)


def assert_lane_change_reference(page: Page) -> None:
    """The path plot's reference: 0, up to the side lane's 3.5 m, back to 0."""
    wait_for_plot(page, "#plot-path", 10)
    reference = page.evaluate(REFERENCE_JS)
    assert reference is not None, "no trace named 'reference' in the path plot"
    xs, ys = reference["x"], reference["y"]
    assert len(xs) == len(ys) >= 10
    assert 3.3 <= max(ys) <= 3.6, max(ys)
    assert abs(ys[0]) < NEAR_M and abs(ys[-1]) < NEAR_M, (ys[0], ys[-1])
    assert xs[-1] > EXIT_LANE_FROM_M, "the episode ended before the lane change did"
    entry = [y for x, y in zip(xs, ys, strict=True) if x <= LANE_CHANGE_START_M + SECTION_1]
    side = [y for x, y in zip(xs, ys, strict=True) if SIDE_LANE_FROM_M <= x <= SIDE_LANE_TO_M]
    exit_lane = [y for x, y in zip(xs, ys, strict=True) if x >= EXIT_LANE_FROM_M]
    assert entry and all(abs(y) < NEAR_M for y in entry)
    assert side and all(abs(y - ISO_3888_1_LATERAL_OFFSET_M) < NEAR_M for y in side)
    assert exit_lane and all(abs(y) < NEAR_M for y in exit_lane)
    # up, then back: the peak lies between the two straight lanes
    peak = ys.index(max(ys))
    assert LANE_CHANGE_START_M + SECTION_1 < xs[peak] < EXIT_LANE_FROM_M


def test_lane_change_from_the_form_hides_the_sine_fields_and_plots_the_reference(
    page: Page, server: ServerProcess
) -> None:
    page.goto(f"{server.base_url}/#/new")
    page.select_option("#f-algorithm", "always")
    page.click("#advanced-scenario > summary")
    kind = page.locator('[id="f-scenario.path.kind"]')
    expect(kind).to_have_value("sine")
    for name in SINE_FIELDS:
        expect(field(page, name)).to_be_visible()
    for name in LANE_CHANGE_FIELDS + OTHER_KINDS_FIELDS:
        expect(field(page, name)).to_be_hidden()
    # The vehicle, plant and measurement noise settings are ordinary fields of the section.
    expect(page.locator('[id="f-scenario.vehicle"] option')).to_have_text(
        ["paper", "light", "heavy"]
    )
    expect(page.locator('[id="f-scenario.plant_mismatch"]')).to_have_value("paper")
    expect(page.locator('[id="f-scenario.measurement_noise_std"]')).to_be_visible()
    expect(page.locator('[id="f-scenario.measurement_noise_std"]')).to_have_value("")

    kind.select_option("double_lane_change")
    for name in SINE_FIELDS + OTHER_KINDS_FIELDS:
        expect(field(page, name)).to_be_hidden()
    for name in LANE_CHANGE_FIELDS:
        expect(field(page, name)).to_be_visible()
    expect(page.locator('[id="f-scenario.path.start_m"]')).to_have_value("20")
    expect(page.locator('[id="f-scenario.path.lateral_offset_m"]')).to_have_value("3.5")
    expect(page.locator('[id="f-scenario.episode_duration_s"]')).to_have_value(f"{EPISODE_S:g}")
    response = click_submit_run(page)
    assert response.status == 201, response.text()
    sent = response.request.post_data_json
    assert sent is not None
    # the lane change's fields only: the sine's would be refused (extra fields are forbidden)
    assert sent["scenario"] == {
        "path": {
            "kind": "double_lane_change",
            "start_m": LANE_CHANGE_START_M,
            "lateral_offset_m": ISO_3888_1_LATERAL_OFFSET_M,
        },
    }

    page.wait_for_url(re.compile(r"#/runs/\d+$"))
    run_id = int(page.url.rsplit("/", 1)[1])
    expect(page.locator(".page-head .badge")).to_have_attribute(
        "data-status", "succeeded", timeout=RUN_DONE_TIMEOUT_MS
    )
    expect(settings_row(page, "Path")).to_have_text(
        "double lane change (ISO 3888-1), offset 3.5 m from l_x = 20 m"
    )
    assert_lane_change_reference(page)

    # "New run from" this run: the form comes back on the lane change, sine fields hidden.
    page.goto(f"{server.base_url}/#/new?from={run_id}")
    expect(page.locator('[id="f-scenario.path.kind"]')).to_have_value("double_lane_change")
    expect(field(page, "scenario.path.amplitude_m")).to_be_hidden()
    expect(field(page, "scenario.path.start_m")).to_be_attached()


def test_a_short_ddqn_run_follows_the_lane_change(page: Page, server: ServerProcess) -> None:
    run = submit_run(server.base_url, DDQN_LANE_CHANGE_RUN)
    finished = wait_for_run(
        server.base_url, run["id"], {"succeeded"}, timeout_s=RUN_DONE_TIMEOUT_MS / 1000
    )
    assert finished["config"]["scenario"]["path"] == {
        "kind": "double_lane_change",
        "start_m": LANE_CHANGE_START_M,
        "lateral_offset_m": ISO_3888_1_LATERAL_OFFSET_M,
    }
    page.goto(f"{server.base_url}/#/runs/{run['id']}")
    expect(page.locator(".page-head .badge")).to_have_attribute("data-status", "succeeded")
    expect(settings_row(page, "Path")).to_contain_text("double lane change (ISO 3888-1)")
    assert_lane_change_reference(page)


def test_waypoints_are_typed_as_pairs_and_sent_as_a_list(page: Page, idle_server) -> None:
    page.goto(f"{idle_server.base_url}/#/new")
    page.select_option("#f-algorithm", "always")
    page.click("#advanced-scenario > summary")
    page.locator('[id="f-scenario.path.kind"]').select_option("waypoints")
    points = page.locator('[id="f-scenario.path.points"]')
    expect(points).to_be_visible()
    assert points.evaluate("(el) => el.tagName") == "TEXTAREA"
    for name in SINE_FIELDS + LANE_CHANGE_FIELDS:
        expect(field(page, name)).to_be_hidden()

    # A line that is no pair is refused in the page: nothing is sent.
    points.fill("0, 0\n50")
    page.click("#submit-run")
    error = field(page, "scenario.path.points").locator(".field-error")
    expect(error).to_contain_text("line 2")
    assert httpx.get(f"{idle_server.base_url}/api/runs").json()["total"] == 0

    # The server's refusal (l_x must increase) lands beside the textarea.
    points.fill("0, 0\n0, 1")
    refused = click_submit_run(page)
    assert refused.status == 422
    expect(error).to_contain_text("l_x must increase")
    expect(points).to_have_attribute("aria-invalid", "true")

    points.fill("0, 0\n50 2\n\n[100, 0]")
    response = click_submit_run(page)
    sent = response.request.post_data_json
    assert sent is not None
    assert sent["scenario"] == {
        "path": {"kind": "waypoints", "points": [[0, 0], [50, 2], [100, 0]]}
    }
    assert response.status == 201, response.text()
    page.wait_for_url(re.compile(r"#/runs/\d+$"))
    expect(settings_row(page, "Path")).to_have_text("waypoints: 3 points, l_x 0 to 100 m")


def test_the_path_line_describes_every_kind_and_old_configs(page: Page, idle_server) -> None:
    page.goto(f"{idle_server.base_url}/#/runs")
    described = page.evaluate(
        """async () => {
          const {describePath} = await import('/js/views/run-detail.js');
          return [
            {path: {kind: 'sine', amplitude_m: 4, period_m: 50}},
            {path_amplitude_m: 2, path_period_m: 100},  // stored before paths had kinds
            {path: {kind: 'double_lane_change', start_m: 20, lateral_offset_m: 3.5}},
            {path: {kind: 'constant_radius', radius_m: 100, turn_angle_deg: 45,
                    start_m: 20, direction: 'left'}},
            {path: {kind: 'waypoints',
                    points: Array.from({length: 60}, (_, i) => [i * 300 / 59, 0])}},
            {},
          ].map((scenario) => describePath(scenario) ?? null);
        }"""
    )
    assert described == [
        "l_y = 4 sin(2π l_x / 50)",
        "l_y = 2 sin(2π l_x / 100)",
        "double lane change (ISO 3888-1), offset 3.5 m from l_x = 20 m",
        "constant radius 100 m, 45° left from l_x = 20 m",
        "waypoints: 60 points, l_x 0 to 300 m",
        None,
    ]

"""Curating results in the browser: notes edited on the run page survive a reload and are shown
as text; the runs table filters by them; compare shows the config keys that differ."""

from __future__ import annotations

import httpx
from playwright.sync_api import expect

from tests.browser.browser_helpers import submit_run

NOTES = "Converged after 40k steps.\n\n- cost **0.13**\n<img src=x onerror=alert(1)>"


def _runs(base_url: str) -> tuple[int, int]:
    """Two queued ddqn runs (the idle server has no worker) that differ in a nested
    hyperparameter and in the scenario."""
    first = submit_run(
        base_url,
        {"algorithm": "ddqn", "name": "lr 1e-3", "hyperparameters": {"learning_rate": 1e-3}},
    )
    second = submit_run(
        base_url,
        {
            "algorithm": "ddqn",
            "name": "lr 5e-4",
            "hyperparameters": {"learning_rate": 5e-4},
            "scenario": {"dt_s": 0.1},
        },
    )
    return first["id"], second["id"]


def test_notes_edited_on_the_run_page_survive_a_reload(page, idle_server, screenshot) -> None:
    base = idle_server.base_url
    first, second = _runs(base)
    page.goto(f"{base}/#/runs/{first}")
    expect(page.locator("#run-notes-empty")).to_be_visible()
    page.click("#edit-notes")
    page.fill("#edit-name", "lr 1e-3 (baseline)")
    page.fill("#edit-tags", "curated, lr-sweep")
    page.fill("#edit-notes-text", NOTES)
    with page.expect_response(
        lambda r: r.url.endswith(f"/api/runs/{first}") and r.request.method == "PATCH"
    ) as response:
        page.click("#save-notes")
    assert response.value.status == 200, response.value.text()
    expect(page.locator("#run-notes")).to_have_text(NOTES)
    expect(page.locator(".page-head h1")).to_have_text("lr 1e-3 (baseline)")

    page.reload()
    notes = page.locator("#run-notes")
    expect(notes).to_have_text(NOTES)
    assert notes.inner_text().count("\n") >= 3  # line breaks kept (pre-wrap)
    assert notes.locator("img").count() == 0  # text, never HTML
    expect(page.locator(".page-head h1")).to_have_text("lr 1e-3 (baseline)")
    screenshot(page, "run-notes.png")
    run = httpx.get(f"{base}/api/runs/{first}").json()
    assert run["notes"] == NOTES and run["tags"] == ["curated", "lr-sweep"]

    # A refused value appears beside its field and nothing is saved.
    page.click("#edit-notes")
    page.fill("#edit-tags", 'bad"tag')
    page.click("#save-notes")
    expect(page.locator("#edit-tags-error")).to_be_visible()
    page.click("#cancel-notes")
    expect(page.locator("#run-notes")).to_have_text(NOTES)
    assert httpx.get(f"{base}/api/runs/{first}").json()["tags"] == ["curated", "lr-sweep"]

    # The runs table filters by note text.
    page.goto(f"{base}/#/runs")
    expect(page.locator("#runs-table tbody tr")).to_have_count(2)
    page.fill("#notes-filter", "converged")
    expect(page.locator("#runs-table tbody tr")).to_have_count(1)
    expect(page.locator(f'#runs-table tr[data-run-id="{first}"]')).to_be_visible()
    assert "notes=converged" in page.url
    assert second != first


def test_compare_shows_the_config_keys_that_differ(page, idle_server, screenshot) -> None:
    base = idle_server.base_url
    first, second = _runs(base)
    page.goto(f"{base}/#/compare?ids={first},{second}")
    table = page.locator("#config-diff")
    row = table.locator('tr[data-key="hyperparameters.learning_rate"]')
    expect(row).to_be_visible()
    expect(row.locator("td")).to_have_text(["hyperparameters.learning_rate", "0.001", "0.0005"])
    expect(table.locator('tr[data-key="scenario.dt_s"] td')).to_have_text(
        ["scenario.dt_s", "0.2", "0.1"]
    )
    expect(table.locator("tbody tr")).to_have_count(2)  # the rest is equal: folded away
    folded = page.locator("#config-equal")
    expect(folded.locator("summary")).to_contain_text("equal keys hidden")
    expect(folded.locator('tr[data-key="hyperparameters.gamma"]')).to_be_hidden()
    folded.locator("summary").click()
    expect(folded.locator('tr[data-key="hyperparameters.gamma"]')).to_be_visible()
    href = page.locator("#export-config-csv").get_attribute("href")
    assert href == f"/api/compare/config.csv?ids={first},{second}"
    csv = httpx.get(f"{base}{href}")
    assert csv.status_code == 200 and "hyperparameters.learning_rate" in csv.text
    screenshot(page, "compare-config-diff.png")

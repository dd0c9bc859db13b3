"""With EMPC_API_TOKEN set, the dashboard sends the token from its settings box on mutations."""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest
from playwright.sync_api import expect

from tests.browser.server_process import ServerProcess, start_server

pytestmark = [pytest.mark.browser, pytest.mark.timeout(120)]

API_TOKEN = "browser-test-token-4f1c"


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    yield from start_server(tmp_path_factory, {"EMPC_API_TOKEN": API_TOKEN})


def test_token_from_settings_is_sent_on_mutating_requests(page, server, screenshot) -> None:
    page.goto(f"{server.base_url}/#/new")
    expect(page.locator("#token-indicator")).to_have_text("token required")  # from /healthz
    page.select_option("#f-algorithm", "always")

    with page.expect_response(
        lambda r: r.url.endswith("/api/runs") and r.request.method == "POST"
    ) as response:
        page.click("#submit-run")
    assert response.value.status == 401
    assert "authorization" not in response.value.request.headers
    expect(page.locator("#form-error")).to_contain_text("API token")

    page.click("#settings-button")
    page.fill("#settings-token", API_TOKEN)
    screenshot(page, "settings.png")
    page.click("#settings-save")
    expect(page.locator("#token-indicator")).to_have_text("token set")
    assert page.evaluate("() => localStorage.getItem('empc.apiToken')") == API_TOKEN

    with page.expect_request(
        lambda r: r.url.endswith("/api/runs") and r.method == "POST"
    ) as request:
        page.click("#submit-run")
    assert request.value.headers.get("authorization") == f"Bearer {API_TOKEN}"
    page.wait_for_url(re.compile(r"#/runs/\d+$"))

    # Reads never carry the token (they are open, and EventSource could not send it anyway).
    with page.expect_request(lambda r: "/api/runs?" in r.url and r.method == "GET") as listing:
        page.goto(f"{server.base_url}/#/runs")
    assert "authorization" not in listing.value.headers


def test_table_one_panel_asks_for_the_token(page, server) -> None:
    """The dry run is a POST too: without the token the panel says what is missing."""
    with page.expect_response(lambda r: "/api/reproduce?dry_run=true" in r.url) as preview:
        page.goto(f"{server.base_url}/#/new?preset=table1")
    assert preview.value.status == 401
    expect(page.locator("#reproduce-count")).to_contain_text("Set the API token in Settings")
    with page.expect_response(
        lambda r: r.url.endswith("/api/reproduce") and r.request.method == "POST"
    ) as response:
        page.click("#submit-reproduce")
    assert response.value.status == 401
    expect(page.locator("#reproduce-error")).to_contain_text("API token")

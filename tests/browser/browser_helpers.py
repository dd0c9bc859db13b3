"""Small helpers shared by the browser tests: API shortcuts and reading plotly's data."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import httpx

RUN_FINISH_TIMEOUT_S = 90.0
TERMINAL_STATUSES = {"succeeded", "failed", "cancelled"}


def submit_run(base_url: str, body: dict[str, Any], token: str | None = None) -> dict[str, Any]:
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    response = httpx.post(f"{base_url}/api/runs", json=body, headers=headers, timeout=10.0)
    assert response.status_code == 201, response.text
    return dict(response.json())


def wait_for_run(
    base_url: str,
    run_id: int,
    statuses: set[str] | None = None,
    timeout_s: float = RUN_FINISH_TIMEOUT_S,
) -> dict[str, Any]:
    """Poll until the run reaches one of ``statuses`` (default: any terminal status)."""
    wanted = statuses or TERMINAL_STATUSES
    deadline = time.monotonic() + timeout_s
    run: dict[str, Any] = {}
    while time.monotonic() < deadline:
        run = httpx.get(f"{base_url}/api/runs/{run_id}", timeout=10.0).json()
        if run["status"] in wanted:
            return run
        if run["status"] in TERMINAL_STATUSES:
            raise AssertionError(
                f"run {run_id} ended {run['status']} (wanted {wanted}): {run.get('error')}"
            )
        time.sleep(0.25)
    raise AssertionError(f"run {run_id} still {run.get('status')} after {timeout_s} s")


# Number of points of every trace of a plotly chart (reads the element's `data`, not the DOM).
PLOT_POINTS_JS = """(selector) => {
  const el = document.querySelector(selector);
  if (!el || !Array.isArray(el.data)) return null;
  return el.data.map((trace) => (trace.y ? trace.y.length : 0));
}"""


def plot_points(page: Any, selector: str) -> list[int] | None:
    return page.evaluate(PLOT_POINTS_JS, selector)


def wait_for_plot(
    page: Any, selector: str, min_points: int = 1, timeout_ms: int = 15_000
) -> list[int]:
    """Wait until the chart's first trace has at least ``min_points`` y values."""
    page.wait_for_function(
        """([selector, minimum]) => {
          const el = document.querySelector(selector);
          const first = el && Array.isArray(el.data) && el.data.length ? el.data[0] : null;
          return Boolean(first && first.y && first.y.length >= minimum);
        }""",
        arg=[selector, min_points],
        timeout=timeout_ms,
    )
    points = plot_points(page, selector)
    assert points is not None
    return points


def column_texts(page: Any, table_selector: str, column_index: int) -> list[str]:
    """Text of one column (1-based, as CSS nth-child) of every body row."""
    return [
        text.strip()
        for text in page.locator(
            f"{table_selector} tbody tr td:nth-child({column_index})"
        ).all_inner_texts()
    ]


def click_submit_run(page: Any) -> Any:
    """Click the New run form's submit button; the response of its ``POST /api/runs``."""
    with page.expect_response(
        lambda r: r.url.endswith("/api/runs") and r.request.method == "POST"
    ) as response:
        page.click("#submit-run")
    return response.value


# axe-core from npm (package.json pins it; `npm ci` installs it, as `make install` does).
AXE_PATH = Path(__file__).resolve().parents[2] / "node_modules" / "axe-core" / "axe.min.js"
BLOCKING_IMPACTS = ("serious", "critical")


def axe_violations(page: Any, impacts: tuple[str, ...] = BLOCKING_IMPACTS) -> list[str]:
    """axe-core's violations of ``impacts`` on the page as it is, one line per rule and node."""
    assert AXE_PATH.is_file(), f"{AXE_PATH} is missing: run `npm ci`"
    if not page.evaluate("() => typeof window.axe === 'object'"):
        page.add_script_tag(path=str(AXE_PATH))
    result = page.evaluate(
        """async () => {
          const report = await window.axe.run(document, {resultTypes: ['violations']});
          return report.violations.map((v) => ({
            id: v.id, impact: v.impact,
            nodes: v.nodes.map((n) => n.target.join(' ')).slice(0, 5),
          }));
        }"""
    )
    return [
        f"{v['impact']} {v['id']}: {', '.join(v['nodes'])}"
        for v in result
        if v["impact"] in impacts
    ]

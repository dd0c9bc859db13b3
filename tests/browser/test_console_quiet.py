"""A quiet console: the dashboard's main flows log no console error and get no 4xx/5xx answer.

Runs list, new run form, submit, a live run page (from its first episodes through its first
evaluation to the end), a finished run page seen twice (the second time from conditional
requests), compare (with runs that have no trace yet) and the reproduce panel. Every request,
console message and page error is watched; one test per flow, each with runs of its own.

The server has no worker: each test writes its runs through the real queue (``db.queue``, as a
worker does), so a run is exactly as far as the test needs it to be, with no training time.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import httpx
import pytest
from playwright.sync_api import ConsoleMessage, Page, Response, expect
from sqlalchemy import Engine

from db import queue
from db.engine import make_engine
from tests.api.conftest import claim_run, config_dict, sample_trace, store_finished_run
from tests.browser.browser_helpers import wait_for_plot
from tests.browser.server_process import ServerProcess, require_chromium

pytestmark = [pytest.mark.browser, pytest.mark.timeout(180)]

TRACE_STEPS = 60
LEASE_S = 120.0
LIVE_TIMEOUT_MS = 20_000


class Watch:
    """Console errors, page errors and 4xx/5xx responses of one page, plus every response."""

    def __init__(self, page: Page) -> None:
        self.problems: list[str] = []
        self.responses: list[tuple[str, int]] = []
        page.on("console", self._on_console)
        page.on("pageerror", lambda error: self.problems.append(f"page error: {error}"))
        page.on("response", self._on_response)

    def _on_console(self, message: ConsoleMessage) -> None:
        if message.type == "error":
            self.problems.append(f"console error: {message.text} ({message.location})")

    def _on_response(self, response: Response) -> None:
        self.responses.append((response.url, response.status))
        if response.status >= 400:
            request = response.request
            self.problems.append(f"{response.status} for {request.method} {response.url}")

    def statuses(self, pattern: str) -> list[int]:
        """Statuses of the responses whose URL matches ``pattern``, in order."""
        return [status for url, status in self.responses if re.search(pattern, url)]

    def assert_quiet(self) -> None:
        assert not self.problems, "\n".join(self.problems)


@pytest.fixture(scope="module")
def quiet_data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("console-server") / "data"


@pytest.fixture(scope="module")
def quiet_server(quiet_data_dir: Path) -> Iterator[ServerProcess]:
    """A server without a worker, on ``quiet_data_dir``; its event streams poll quickly."""
    require_chromium()
    log = quiet_data_dir.parent / "server.log"
    process = ServerProcess(quiet_data_dir, log, {"EMPC_SSE_POLL_INTERVAL_S": "0.1"}, workers=0)
    try:
        process.wait_ready()
        yield process
    finally:
        process.stop()


@pytest.fixture
def store(quiet_server: ServerProcess, quiet_data_dir: Path) -> Iterator[Engine]:
    """The server's database, written the way a worker writes it."""
    engine = make_engine(f"sqlite:///{(quiet_data_dir / 'empc.sqlite3').resolve()}")
    yield engine
    engine.dispose()


@pytest.fixture
def watch(page: Page) -> Watch:
    return Watch(page)


def episodes(first: int, count: int) -> list[Mapping[str, Any]]:
    return [
        {
            "episode": i,
            "env_step": 100 * (i + 1),
            "train_return": -1.0 / (i + 1),
            "A_f": 0.5,
            "E_mpc": 0.06,
            "length": 100,
        }
        for i in range(first, first + count)
    ]


def evaluation(episode: int) -> dict[str, Any]:
    return {
        "episode": episode,
        "env_step": 100 * (episode + 1),
        "eval_return": -0.12,
        "cost": 0.12,
        "A_f": 0.6,
        "E_mpc": 0.06,
        "mpc_solves": 36,
        "mpc_time_s": 0.3,
    }


SUMMARY = {
    "return": -0.13,
    "cost": 0.13,
    "A_f": 0.6,
    "E_mpc": 0.06,
    "mpc_solves": 36.0,
    "mpc_time_s": 0.3,
    "wall_time_s": 1.0,
}


def queued_run(engine: Engine, name: str, algorithm: str = "always") -> int:
    return queue.enqueue(engine, config_dict(algorithm, rho_c=0.01), name=name)


def test_runs_list_is_quiet(page: Page, watch: Watch, quiet_server: ServerProcess, store) -> None:
    finished = [store_finished_run(store, seed=seed, name=f"list {seed}") for seed in (1, 2)]
    waiting = queued_run(store, "list queued")
    page.goto(f"{quiet_server.base_url}/#/runs")
    for run_id in (*finished, waiting):
        expect(page.locator(f'#runs-table tr[data-run-id="{run_id}"]')).to_be_visible()
    page.click('#runs-table th[data-sort="rho_c"]')
    page.fill("input[type=search]", "list")
    expect(page.locator("#runs-table tbody tr")).to_have_count(3)
    page.select_option("select[name=status]", "queued")
    expect(page.locator(f'#runs-table tr[data-run-id="{waiting}"]')).to_be_visible()
    page.wait_for_timeout(500)
    watch.assert_quiet()


def test_new_run_form_and_submit_are_quiet(
    page: Page, watch: Watch, quiet_server: ServerProcess
) -> None:
    """The submitted run stays queued (no worker): its page asks for no trace and logs nothing."""
    page.goto(f"{quiet_server.base_url}/#/new")
    page.select_option("#f-algorithm", "ddqn")
    page.select_option("#f-algorithm", "always")
    page.fill("#f-name", "console submit")
    page.click("#advanced-scenario > summary")
    page.fill('[id="f-scenario.episode_duration_s"]', "4")
    with page.expect_response(
        lambda r: r.url.endswith("/api/runs") and r.request.method == "POST"
    ) as response:
        page.click("#submit-run")
    assert response.value.status == 201
    page.wait_for_url(re.compile(r"#/runs/\d+$"))
    expect(page.locator(".page-head .badge")).to_have_attribute("data-status", "queued")
    expect(page.locator("#trace-empty")).to_contain_text("Appears after the first evaluation")
    page.wait_for_timeout(1500)  # the event stream polls; nothing may fail meanwhile
    watch.assert_quiet()
    assert watch.statuses(r"/trace\b") == []  # nothing evaluated: nothing asked for
    run_id = int(page.url.rsplit("/", 1)[1])
    httpx.post(f"{quiet_server.base_url}/api/runs/{run_id}/cancel", timeout=10.0)


def test_live_run_page_is_quiet_from_first_episode_to_the_end(
    page: Page, watch: Watch, quiet_server: ServerProcess, store
) -> None:
    run_id = queued_run(store, "console live", "ddqn")
    page.goto(f"{quiet_server.base_url}/#/runs/{run_id}")
    expect(page.locator(".page-head .badge")).to_have_attribute("data-status", "queued")
    lease = claim_run(store, run_id)
    queue.write_batch(store, lease, queue.MetricBatch(episodes=episodes(0, 3)), lease_s=LEASE_S)
    expect(page.locator(".page-head .badge")).to_have_attribute(
        "data-status", "running", timeout=LIVE_TIMEOUT_MS
    )
    wait_for_plot(page, "#plot-train-return", 3, timeout_ms=LIVE_TIMEOUT_MS)
    assert watch.statuses(r"/trace\b") == []  # episodes, but no evaluation yet
    queue.write_batch(
        store,
        lease,
        queue.MetricBatch(
            episodes=episodes(3, 2),
            evaluations=[evaluation(4)],
            traces=[(4, sample_trace(TRACE_STEPS))],
            progress=0.5,
        ),
        lease_s=LEASE_S,
    )
    wait_for_plot(page, "#plot-tracking", TRACE_STEPS, timeout_ms=LIVE_TIMEOUT_MS)
    queue.complete(store, lease, SUMMARY, batch=queue.MetricBatch(episodes=episodes(5, 2)))
    expect(page.locator(".page-head .badge")).to_have_attribute(
        "data-status", "succeeded", timeout=LIVE_TIMEOUT_MS
    )
    page.wait_for_timeout(500)  # the last fetches after the end
    watch.assert_quiet()
    assert set(watch.statuses(r"/trace\b")) == {200}


def test_finished_run_page_twice_is_quiet_and_revalidates(
    page: Page, watch: Watch, quiet_server: ServerProcess, store
) -> None:
    """The second visit gets the run's data from the browser's cache, revalidated with the
    ETags of the first (Resource Timing: a validated entry transfers headers only)."""
    run_id = store_finished_run(store, trace_steps=TRACE_STEPS, name="console finished")
    url = f"{quiet_server.base_url}/#/runs/{run_id}"
    page.goto(url)
    wait_for_plot(page, "#plot-tracking", TRACE_STEPS)
    page.goto("about:blank")
    with page.expect_response(lambda r: f"/api/runs/{run_id}/trace?" in r.url) as again:
        page.goto(url)
    wait_for_plot(page, "#plot-tracking", TRACE_STEPS)
    assert again.value.request.header_value("if-none-match") is not None
    sizes = page.evaluate(
        """(path) => performance.getEntriesByType('resource')
          .filter((e) => new URL(e.name).pathname.startsWith(path))
          .map((e) => [new URL(e.name).pathname, e.transferSize, e.encodedBodySize])""",
        f"/api/runs/{run_id}",
    )
    data = {path: (sent, body) for path, sent, body in sizes}
    for path in (f"/api/runs/{run_id}", f"/api/runs/{run_id}/trace"):
        sent, body = data[path]
        assert 0 < sent < body, f"{path} was not revalidated: {sizes}"
    watch.assert_quiet()


def test_compare_with_runs_not_evaluated_yet_is_quiet(
    page: Page, watch: Watch, quiet_server: ServerProcess, store
) -> None:
    finished = [store_finished_run(store, seed=seed, trace_steps=TRACE_STEPS) for seed in (3, 4)]
    waiting = queued_run(store, "compare queued")
    running = queued_run(store, "compare running", "ddqn")
    lease = claim_run(store, running)
    queue.write_batch(store, lease, queue.MetricBatch(episodes=episodes(0, 4)), lease_s=LEASE_S)
    ids = [*finished, waiting, running]
    page.goto(f"{quiet_server.base_url}/#/compare?ids={','.join(map(str, ids))}")
    expect(page.locator("#compare-runs tbody tr")).to_have_count(len(ids))
    wait_for_plot(page, "#plot-compare-tracking", TRACE_STEPS)
    # The compared live runs are fetched again every few seconds: one refresh at least.
    page.wait_for_function(
        f"() => performance.getEntriesByType('resource')"
        f".filter((e) => e.name.includes('/api/runs/{waiting}/trace')).length >= 2",
        timeout=LIVE_TIMEOUT_MS,
    )
    watch.assert_quiet()
    assert set(watch.statuses(rf"/api/runs/({waiting}|{running})/trace\b")) == {204}
    queue.complete(store, lease, SUMMARY)
    httpx.post(f"{quiet_server.base_url}/api/runs/{waiting}/cancel", timeout=10.0)


def test_reproduce_panel_is_quiet(page: Page, watch: Watch, quiet_server: ServerProcess) -> None:
    page.goto(f"{quiet_server.base_url}/#/new?preset=table1")
    expect(page.locator("#reproduce-count")).to_contain_text("runs will be queued")
    with page.expect_response(lambda r: "/api/reproduce?dry_run=true" in r.url):
        page.click('#reproduce-budget [data-budget="short"]')
    with page.expect_response(lambda r: "/api/reproduce?dry_run=true" in r.url):
        page.click('#reproduce-grid [data-grid="extended"]')
    page.fill("#reproduce-seeds", "2")
    expect(page.locator("#reproduce-count")).to_contain_text("runs will be queued")
    page.get_by_role("button", name="Sweep", exact=True).click()
    expect(page.locator("#new-run-form")).to_be_visible()
    page.wait_for_timeout(500)
    watch.assert_quiet()

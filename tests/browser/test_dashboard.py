"""The dashboard in a real browser against a real server with one worker.

Every test sets up what it needs and passes in any order: runs another test reads come from
module-scoped fixtures (``baseline_runs``, ``finished_always_run``, ``checkpoint_run``) on the
shared server, and a test that counts every run or sweep of the server (the empty state, the
filters, reproducing Table I) gets a fresh ``idle_server`` of its own. Plan sizes are computed
from the planners of ``worker.config``, never written down.
"""

from __future__ import annotations

import csv
import hashlib
import io
import re
from pathlib import Path
from typing import Any

import httpx
import pytest
from playwright.sync_api import Dialog, expect

from tests.browser.browser_helpers import (
    column_texts,
    plot_points,
    submit_run,
    wait_for_plot,
    wait_for_run,
)
from tests.browser.server_process import ServerProcess
from worker.config.grids import API_GRID_NAMES, GRIDS, grid_runs, reproduce_sweep_name
from worker.config.grids.planning import DEFAULT_GRID_SEEDS


def trace_length(server: ServerProcess, run_id: int) -> int:
    trace = httpx.get(f"{server.base_url}/api/runs/{run_id}/trace", params={"fields": "t"}).json()
    return int(trace["original_points"])


def read_csv(path: str | Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(Path(path).read_text(encoding="utf-8"))))


pytestmark = [pytest.mark.browser, pytest.mark.timeout(120)]

SHORT_EPISODE_S = 4.0  # 20 steps of 0.2 s: the form's scenario section sets it
SHORT_STEPS = round(SHORT_EPISODE_S / 0.2)
RUN_DONE_TIMEOUT_MS = 90_000
LEARNED_STEPS = 2000  # ~20 episodes: long enough to watch it live, short enough for the budget
# A small ddqn run at one of Table I's rho_c values: it saves checkpoints and has a paper cell.
CHECKPOINT_RUN = {
    "algorithm": "ddqn",
    "rho_c": 0.001,
    "total_steps": 300,
    "scenario": {"episode_duration_s": SHORT_EPISODE_S},
    "hyperparameters": {"hidden_sizes": [16], "learning_starts": 50},
    "name": "ddqn checkpoints",
}


def planned_runs(grid: str, budget: str, seeds: int) -> int:
    """How many runs the planner puts in a grid: what the panel and the API must announce."""
    return len(grid_runs(grid, budget, seeds))


def run_total(server: ServerProcess) -> int:
    return int(httpx.get(f"{server.base_url}/api/runs").json()["total"])


@pytest.fixture(scope="module")
def finished_always_run(server: ServerProcess) -> dict[str, Any]:
    """A short time-triggered baseline run on the shared server, finished."""
    run = submit_run(
        server.base_url,
        {
            "algorithm": "always",
            "scenario": {"episode_duration_s": SHORT_EPISODE_S},
            "name": "always baseline",
        },
    )
    return wait_for_run(server.base_url, run["id"], {"succeeded"})


@pytest.fixture(scope="module")
def checkpoint_run(server: ServerProcess) -> dict[str, Any]:
    """``CHECKPOINT_RUN`` on the shared server, finished (it saved its model checkpoints)."""
    run = submit_run(server.base_url, CHECKPOINT_RUN)
    return wait_for_run(server.base_url, run["id"], {"succeeded"})


def test_empty_state_offers_new_run_and_table_one(page, idle_server, screenshot) -> None:
    page.goto(f"{idle_server.base_url}/")
    expect(page).to_have_url(re.compile(r"#/runs$"))
    empty = page.locator("#runs-empty")
    expect(empty).to_contain_text("No runs yet")
    expect(empty.get_by_role("link", name="Reproduce Table I")).to_have_attribute(
        "href", "#/new?preset=table1"
    )
    screenshot(page, "runs-empty.png")


def test_validation_error_from_the_api_is_shown_beside_the_field(page, server, screenshot) -> None:
    runs_before = run_total(server)
    page.goto(f"{server.base_url}/#/new")
    page.select_option("#f-algorithm", "always")
    page.fill("#f-rho_c", "-1")
    with page.expect_response(
        lambda r: r.url.endswith("/api/runs") and r.request.method == "POST"
    ) as response:
        page.click("#submit-run")
    assert response.value.status == 422
    error = page.locator('[data-field="rho_c"] .field-error')
    expect(error).to_be_visible()
    expect(error).to_contain_text(re.compile(r"greater than or equal|>=|≥", re.I))
    expect(page.locator("#f-rho_c")).to_have_attribute("aria-invalid", "true")
    expect(page).to_have_url(re.compile(r"#/new"))  # nothing submitted, still on the form
    screenshot(page, "new-run-validation-error.png")
    assert run_total(server) == runs_before


def test_table_one_panel_counts_the_runs_without_queueing(page, server, screenshot) -> None:
    """The shared server never holds a reproduce sweep (that test has its own server)."""
    paper_runs = planned_runs("table1", "paper", DEFAULT_GRID_SEEDS)
    short_runs = planned_runs("table1", "short", 1)
    extended_runs = planned_runs("extended", "short", 1)
    short_name = reproduce_sweep_name("table1", "short")
    runs_before = run_total(server)
    page.goto(f"{server.base_url}/#/new")
    with page.expect_response(lambda r: "/api/reproduce?dry_run=true" in r.url) as preview:
        page.click("#preset-table1")
    assert preview.value.request.post_data_json == {
        "grid": "table1",
        "budget": "paper",
        "seeds": DEFAULT_GRID_SEEDS,
    }
    # The grid buttons are the registry's (GET /api/grids), Table I first.
    expect(page.locator("#reproduce-grid [data-grid]")).to_have_count(len(API_GRID_NAMES))
    expect(page.locator('#reproduce-grid [data-grid="robust"]')).to_have_text(GRIDS["robust"].title)
    expect(page.locator("#new-run-form")).to_be_hidden()
    expect(page).to_have_url(re.compile(r"#/new\?preset=table1$"))
    expect(page.locator("#reproduce-count")).to_have_text(
        f"{paper_runs} runs will be queued (new sweep)."
    )
    expect(page.locator("#submit-reproduce")).to_have_text(f"Queue {paper_runs} runs")
    page.click('#reproduce-budget [data-budget="short"]')
    page.fill("#reproduce-seeds", "1")
    expect(page.locator("#reproduce-count")).to_have_text(
        f"{short_runs} runs will be queued (new sweep)."
    )
    expect(page.locator("#reproduce-sweep-name")).to_have_text(short_name)
    # The extended grid is its own sweep; switching back restores Table I's.
    with page.expect_response(lambda r: "/api/reproduce?dry_run=true" in r.url) as extended:
        page.click('#reproduce-grid [data-grid="extended"]')
    assert extended.value.request.post_data_json["grid"] == "extended"
    expect(page.locator("#reproduce-count")).to_have_text(
        f"{extended_runs} runs will be queued (new sweep)."
    )
    expect(page.locator("#reproduce-sweep-name")).to_have_text(
        reproduce_sweep_name("extended", "short")
    )
    expect(page.locator("#reproduce-grid-text")).to_contain_text("steps-since-event ablation")
    page.click('#reproduce-grid [data-grid="robust"]')
    expect(page.locator("#reproduce-sweep-name")).to_have_text(
        reproduce_sweep_name("robust", "short")
    )
    expect(page.locator("#reproduce-count")).to_have_text(
        f"{planned_runs('robust', 'short', 1)} runs will be queued (new sweep)."
    )
    page.click('#reproduce-grid [data-grid="table1"]')
    expect(page.locator("#reproduce-sweep-name")).to_have_text(short_name)
    page.fill("#reproduce-seeds", "0")
    expect(page.locator('[data-field="seeds"] .field-error')).to_have_text("between 1 and 100")
    expect(page.locator("#submit-reproduce")).to_be_disabled()
    page.fill("#reproduce-seeds", "1")
    expect(page.locator("#submit-reproduce")).to_be_enabled()
    screenshot(page, "new-run-reproduce.png")
    # The dry runs wrote nothing; Sweep mode brings the ordinary form back.
    assert run_total(server) == runs_before
    page.get_by_role("button", name="Sweep", exact=True).click()
    expect(page.locator("#new-run-form")).to_be_visible()
    expect(page.locator("#reproduce-panel")).to_be_hidden()


def test_submit_a_run_from_the_form_and_watch_it_finish(page, server, screenshot) -> None:
    page.goto(f"{server.base_url}/#/new")
    page.select_option("#f-algorithm", "always")
    page.fill("#f-name", "browser smoke")
    page.fill("#f-tags", "browser")
    page.click("#advanced-scenario > summary")
    page.fill('[id="f-scenario.episode_duration_s"]', str(SHORT_EPISODE_S))
    with page.expect_response(
        lambda r: r.url.endswith("/api/runs") and r.request.method == "POST"
    ) as response:
        page.click("#submit-run")
    assert response.value.status == 201
    sent = response.value.request.post_data_json
    assert sent["algorithm"] == "always"
    assert sent["scenario"] == {"episode_duration_s": SHORT_EPISODE_S}

    page.wait_for_url(re.compile(r"#/runs/\d+$"))
    run_id = int(page.url.rsplit("/", 1)[1])
    expect(page.locator(".page-head .badge")).to_have_attribute(
        "data-status", "succeeded", timeout=RUN_DONE_TIMEOUT_MS
    )

    # Every evaluation plot has the episode's steps, read from plotly's own data.
    assert wait_for_plot(page, "#plot-tracking", SHORT_STEPS)[0] == SHORT_STEPS
    triggers = plot_points(page, "#plot-triggers")
    assert triggers and triggers[0] == SHORT_STEPS
    trigger_values = page.evaluate("() => document.querySelector('#plot-triggers').data[0].y")
    assert set(trigger_values) == {1}, "the always baseline triggers at every step"
    path = plot_points(page, "#plot-path")
    assert path and path[0] == SHORT_STEPS and path[1] == SHORT_STEPS  # reference and vehicle
    inputs = plot_points(page, "#plot-inputs")
    assert inputs == [SHORT_STEPS, SHORT_STEPS]  # T_f and beta_f
    solves = plot_points(page, "#plot-solve-times")
    assert solves and sum(solves) == SHORT_STEPS  # one solve per step
    assert wait_for_plot(page, "#plot-train-return", 1)[1] >= 1
    expect(page.locator('[data-metric="A_f"] .value')).to_have_text("1.000")
    expect(page.locator("#download-trace")).to_be_visible()

    stored = httpx.get(f"{server.base_url}/api/runs/{run_id}").json()
    assert stored["name"] == "browser smoke" and stored["tags"] == ["browser"]
    screenshot(page, "run-detail-baseline.png")


@pytest.mark.readme_screenshots
def test_live_training_curves_update_while_running(page, server, screenshot) -> None:
    run = submit_run(
        server.base_url,
        {
            "algorithm": "ddqn",
            "rho_c": 0.001,
            "seed": 1,
            "total_steps": LEARNED_STEPS,
            "eval_every_episodes": 5,
            "name": "ddqn live",
            "hyperparameters": {"learning_starts": 100},
        },
    )
    page.goto(f"{server.base_url}/#/runs/{run['id']}")
    badge = page.locator(".page-head .badge")
    expect(badge).to_have_attribute("data-status", "running", timeout=RUN_DONE_TIMEOUT_MS)
    # Points arrive through server-sent events while the run is still running.
    first = wait_for_plot(page, "#plot-train-return", 1, timeout_ms=RUN_DONE_TIMEOUT_MS)[0]
    seen_while_running = badge.get_attribute("data-status") == "running"
    if seen_while_running:
        screenshot(page, "run-detail-live.png")
    expect(badge).to_have_attribute("data-status", "succeeded", timeout=RUN_DONE_TIMEOUT_MS)
    episodes = httpx.get(f"{server.base_url}/api/runs/{run['id']}/episodes").json()["items"]
    assert len(episodes) >= LEARNED_STEPS // 100  # diverged episodes end early: maybe more
    final = wait_for_plot(page, "#plot-train-return", len(episodes))[0]
    assert seen_while_running and final > first, (first, final)
    assert final == len(episodes)
    evaluation_markers = plot_points(page, "#plot-train-af")
    assert evaluation_markers and len(evaluation_markers) == 3 and evaluation_markers[2] >= 1
    wait_for_plot(page, "#plot-tracking", 2)
    screenshot(page, "run-detail.png")
    # Smoothing and log axis re-draw from the same data.
    page.check("#log-y")
    assert (
        page.evaluate("() => document.querySelector('#plot-train-return').layout.yaxis.type")
        == "log"
    )


def test_model_checkpoints_are_listed_and_download(
    page, server, checkpoint_run, screenshot
) -> None:
    run = checkpoint_run
    page.goto(f"{server.base_url}/#/runs/{run['id']}")
    expect(page.locator(".page-head .badge")).to_have_attribute(
        "data-status", "succeeded", timeout=RUN_DONE_TIMEOUT_MS
    )
    listed = httpx.get(f"{server.base_url}/api/runs/{run['id']}/artifacts").json()
    assert {"final", "best"} <= {artifact["kind"] for artifact in listed}
    rows = page.locator("#artifacts-table tbody tr")
    expect(rows).to_have_count(len(listed))
    for artifact in listed:
        row = page.locator(f'#artifacts-table tbody tr[data-kind="{artifact["kind"]}"]')
        expect(row.locator("td").nth(2)).to_have_text(artifact["sha256"][:12])
        expect(row.locator("td").nth(1)).to_contain_text(re.compile(r"^\d+(\.\d)? (B|KiB|MiB)$"))
    final = next(artifact for artifact in listed if artifact["kind"] == "final")
    final_link = f'#artifacts-table a[data-artifact-id="{final["id"]}"]'
    with page.expect_download() as download:
        page.click(final_link)
    saved = Path(download.value.path())
    assert hashlib.sha256(saved.read_bytes()).hexdigest() == final["sha256"]
    assert saved.stat().st_size == final["size_bytes"]
    assert download.value.suggested_filename.startswith(f"run-{run['id']}-final")
    # In the page, in one step: the card may be re-rendered (live refresh) between a locator's
    # lookup and its scroll.
    page.evaluate("document.getElementById('artifacts')?.scrollIntoView()")
    screenshot(page, "run-detail-checkpoints.png")


def test_baseline_run_says_it_has_no_checkpoint(page, server, finished_always_run) -> None:
    page.goto(f"{server.base_url}/#/runs/{finished_always_run['id']}")
    expect(page.locator("#artifacts-empty")).to_contain_text("saved no model checkpoint")


def test_cancel_a_running_run_from_its_page(page, server, screenshot) -> None:
    run = submit_run(
        server.base_url,
        {"algorithm": "ddqn", "rho_c": 0.01, "total_steps": 1_000_000, "name": "to cancel"},
    )
    page.goto(f"{server.base_url}/#/runs/{run['id']}")
    expect(page.locator(".page-head .badge")).to_have_attribute(
        "data-status", "running", timeout=RUN_DONE_TIMEOUT_MS
    )
    wait_for_plot(page, "#plot-train-return", 1, timeout_ms=RUN_DONE_TIMEOUT_MS)
    page.click("#cancel-run")
    expect(page.locator(".page-head .badge")).to_have_attribute(
        "data-status", "cancelled", timeout=30_000
    )
    expect(page.locator("#run-cancelled")).to_contain_text("cancelled")
    screenshot(page, "run-cancelled.png")


@pytest.fixture(scope="module")
def baseline_runs(server: ServerProcess) -> list[dict[str, Any]]:
    """Two seeds of `random` at one rho_c (a std band) and a `periodic` run, all finished."""
    scenario = {"episode_duration_s": 10.0}
    bodies = [
        {
            "algorithm": "random",
            "rho_c": 0.01,
            "seed": 0,
            "eval_episodes": 6,
            "scenario": scenario,
            "name": "random a",
        },
        {
            "algorithm": "random",
            "rho_c": 0.01,
            "seed": 1,
            "eval_episodes": 6,
            "scenario": scenario,
            "name": "random b",
        },
        {
            "algorithm": "periodic",
            "rho_c": 0.001,
            "seed": 0,
            "eval_episodes": 2,
            "scenario": scenario,
            "hyperparameters": {"period_steps": 3},
            "name": "periodic every 3",
        },
    ]
    runs = [submit_run(server.base_url, body) for body in bodies]
    return [wait_for_run(server.base_url, run["id"], {"succeeded"}) for run in runs]


# The runs of the filter test: two of one algorithm, one tagged, one to cancel, three rho_c values.
FILTER_TEST_RUNS: list[dict[str, Any]] = [
    {"algorithm": "always", "rho_c": 0.001, "name": "browser smoke", "tags": ["browser"]},
    {"algorithm": "random", "rho_c": 0.01, "seed": 0, "name": "random a"},
    {"algorithm": "random", "rho_c": 0.01, "seed": 1, "name": "random b"},
    {
        "algorithm": "periodic",
        "rho_c": 0.1,
        "hyperparameters": {"period_steps": 3},
        "name": "periodic every 3",
    },
    {"algorithm": "ddqn", "rho_c": 0.01, "name": "to cancel"},
]


def test_filter_and_sort_the_runs_table(page, idle_server, screenshot) -> None:
    """On a server of its own (no worker: the runs stay queued), so every count is known."""
    server = idle_server
    runs = [submit_run(server.base_url, body) for body in FILTER_TEST_RUNS]
    cancelled = httpx.post(f"{server.base_url}/api/runs/{runs[-1]['id']}/cancel", timeout=10.0)
    assert cancelled.status_code == 200, cancelled.text
    wait_for_run(server.base_url, runs[-1]["id"], {"cancelled"})
    page.goto(f"{server.base_url}/#/runs")
    table = "#runs-table"
    every_run = len(FILTER_TEST_RUNS)
    assert run_total(server) == every_run
    expect(page.locator(f"{table} tbody tr")).to_have_count(every_run)

    page.select_option("select[name=algorithm]", "random")
    expect(page.locator(f"{table} tbody tr")).to_have_count(2)
    assert set(column_texts(page, table, 5)) == {"random"}
    expect(page).to_have_url(re.compile(r"algorithm=random"))

    page.select_option("select[name=algorithm]", "")
    page.select_option("select[name=status]", "cancelled")
    expect(page.locator(f"{table} tbody tr")).to_have_count(1)
    expect(page.locator(f"{table} tbody tr .badge")).to_have_attribute("data-status", "cancelled")

    page.select_option("select[name=status]", "")
    expect(page.locator(f"{table} tbody tr")).to_have_count(every_run)
    page.fill("input[type=search]", "smoke")
    expect(page.locator(f"{table} tbody tr")).to_have_count(1)
    expect(page.locator(f"{table} tbody tr td.name")).to_contain_text("browser smoke")
    page.fill("input[type=search]", "")
    expect(page.locator(f"{table} tbody tr")).to_have_count(every_run)
    page.click(f"{table} td.name .tag")  # the only tagged run: "browser smoke"
    expect(page.locator(f"{table} tbody tr")).to_have_count(1)
    expect(page.locator("#tag-filter")).to_contain_text("tag: browser")
    page.click("#tag-filter button")
    expect(page.locator(f"{table} tbody tr")).to_have_count(every_run)

    page.click(f'{table} th[data-sort="rho_c"]')
    expect(page.locator(f'{table} th[data-sort="rho_c"]')).to_have_attribute(
        "aria-sort", "ascending"
    )
    ascending = [float(v) for v in column_texts(page, table, 6)]
    assert ascending == sorted(ascending) and ascending[0] < ascending[-1]
    page.click(f'{table} th[data-sort="rho_c"]')
    expect(page.locator(f'{table} th[data-sort="rho_c"]')).to_have_attribute(
        "aria-sort", "descending"
    )
    descending = [float(v) for v in column_texts(page, table, 6)]
    assert descending == sorted(descending, reverse=True)

    # The URL carries the state: a reload (or a shared link) shows the same table.
    expect(page).to_have_url(re.compile(r"sort=-rho_c"))
    page.reload()
    expect(page.locator(f'{table} th[data-sort="rho_c"]')).to_have_attribute(
        "aria-sort", "descending"
    )
    assert [float(v) for v in column_texts(page, table, 6)] == descending
    screenshot(page, "runs.png")


@pytest.mark.readme_screenshots
def test_compare_two_runs(
    page, server, baseline_runs, finished_always_run, checkpoint_run, screenshot
) -> None:
    first, second = baseline_runs[0]["id"], baseline_runs[1]["id"]
    page.goto(f"{server.base_url}/#/runs?algorithm=random")
    page.check(f'#runs-table tr[data-run-id="{first}"] input[type=checkbox]')
    page.check(f'#runs-table tr[data-run-id="{second}"] input[type=checkbox]')
    page.click("text=Compare selected (2)")
    page.wait_for_url(re.compile(r"#/compare\?ids=\d+,\d+$"))
    assert sorted(int(x) for x in page.url.split("ids=")[1].split(",")) == sorted([first, second])

    # Both seeds share algorithm and rho_c: one Table I cell with mean ± std over n = 2.
    cell = page.locator('#table-one-matrix td[data-algorithm="random"]').first
    expect(cell).to_have_class(re.compile(r"\bbest\b"))
    expect(cell).to_contain_text("±")
    expect(page.locator("#compare-runs tbody tr")).to_have_count(2)
    scatter = wait_for_plot(page, "#plot-pareto", 1)
    assert sum(scatter[1:]) == 2  # both runs placed (trace 0 is the Pareto front line)
    steps = [trace_length(server, run_id) for run_id in (first, second)]
    assert min(steps) > 0
    assert wait_for_plot(page, "#plot-compare-tracking", min(steps)) == steps
    assert plot_points(page, "#plot-compare-triggers") == steps
    curves = wait_for_plot(page, "#plot-compare-curves", 6)
    fills = page.evaluate(
        "() => document.querySelector('#plot-compare-curves').data.map((t) => t.fill || '')"
    )
    assert curves == [6, 6, 6] and "tonexty" in fills  # upper, lower (the std band) and mean

    # Add the other fixture runs for the picture (and for a matrix with several cells).
    others = [run["id"] for run in (*baseline_runs, finished_always_run, checkpoint_run)]
    page.fill("#compare-add", ",".join(str(i) for i in others))
    page.click("#compare-add + button")
    expect(page.locator("#compare-runs tbody tr")).to_have_count(len(set(others)))
    rho_c_values = {
        run["config"]["rho_c"] for run in (*baseline_runs, finished_always_run, checkpoint_run)
    }
    # two rows (return, A_f / E_mpc) per rho_c value
    expect(page.locator("#table-one-matrix tbody tr")).to_have_count(2 * len(rho_c_values))
    page.check("#show-paper")  # the paper's Table I numbers under the reproduced cells
    paper_ddqn = '#table-one-matrix tr[data-rho-c="0.001"] td[data-algorithm="ddqn"] .paper-value'
    expect(page.locator(paper_ddqn)).to_have_text("paper 0.152")
    page.wait_for_timeout(500)  # let the last overlays draw before the picture
    screenshot(page, "compare.png")


def test_download_csv_exports(page, server, baseline_runs) -> None:
    first, second = baseline_runs[0]["id"], baseline_runs[1]["id"]
    page.goto(f"{server.base_url}/#/compare?ids={first},{second}")
    expect(page.locator("#table-one-matrix")).to_be_visible()
    with page.expect_download() as download:
        page.click("#export-compare-csv")
    rows = read_csv(download.value.path())
    assert len(rows) == 1 and rows[0]["algorithm"] == "random" and rows[0]["n"] == "2"

    # The runs table exports exactly the rows it shows (filters, sort, page).
    page.goto(f"{server.base_url}/#/runs?algorithm=random&sort=seed")
    expect(page.locator("#runs-table tbody tr")).to_have_count(2)
    with page.expect_download() as download:
        page.click("#export-runs-csv")
    assert download.value.suggested_filename.endswith(".csv")
    rows = read_csv(download.value.path())
    assert [int(r["id"]) for r in rows] == [first, second]

    page.goto(f"{server.base_url}/#/runs/{first}")
    with page.expect_download() as download:
        page.click("#download-episodes")
    rows = read_csv(download.value.path())
    assert len(rows) == 6 and all(float(r["A_f"]) >= 0 for r in rows)


def test_compare_keeps_baseline_settings_apart(page, server) -> None:
    """Two periodic schedules at one rho_c: one collapsed column (the better one), or two."""
    bodies = [
        {
            "algorithm": "periodic",
            "rho_c": 0.1,
            "scenario": {"episode_duration_s": 4.0},
            "hyperparameters": {"period_steps": period},
            "name": f"periodic k{period} at 0.1",
        }
        for period in (1, 4)
    ]
    runs = [submit_run(server.base_url, body) for body in bodies]
    done = [wait_for_run(server.base_url, run["id"], {"succeeded"}) for run in runs]
    costs = {
        run["config"]["hyperparameters"]["period_steps"]: run["summary"]["cost"] for run in done
    }
    cheaper = min(costs, key=lambda k: costs[k])
    page.goto(f"{server.base_url}/#/compare?ids={done[0]['id']},{done[1]['id']}")
    collapsed = page.locator('#table-one-matrix tr[data-rho-c="0.1"] td[data-method="periodic"]')
    expect(collapsed).to_have_count(1)
    expect(collapsed.locator(".variant-note")).to_have_text(f"k{cheaper}")
    expect(collapsed).not_to_contain_text("±")  # one run per schedule: nothing was averaged
    page.uncheck("#best-variant")
    header = page.locator("#table-one-matrix thead th[data-method]")
    expect(header).to_have_text(["periodic[k1]", "periodic[k4]"])


def test_failed_run_shows_its_error(page, server, finished_always_run, screenshot) -> None:
    # A failed run cannot be provoked from the public API, so its API answers are substituted.
    run = finished_always_run
    failed = {
        **run,
        "id": 4242,
        "status": "failed",
        "name": "diverging sac",
        "progress": 0.3,
        "error": "RuntimeError: MPC solver failed 20 times in a row at step 57",
        "summary": dict.fromkeys(run["summary"]),
    }
    page.route("**/api/runs/4242", lambda route: route.fulfill(json=failed))
    page.route(
        "**/api/runs/4242/episodes*",
        lambda route: route.fulfill(
            json={
                "run_id": 4242,
                "status": "failed",
                "progress": 0.3,
                "items": [],
                "evaluations": [],
                "last_episode": -1,
            }
        ),
    )
    page.route(
        "**/api/runs/4242/trace*",
        lambda route: route.fulfill(status=404, json={"detail": "no trace"}),
    )
    page.goto(f"{server.base_url}/#/runs/4242")
    expect(page.locator("#run-error")).to_contain_text("MPC solver failed 20 times")
    expect(page.locator(".page-head .badge")).to_have_attribute("data-status", "failed")
    expect(page.locator("#retry-run")).to_be_visible()
    expect(page.locator("#trace-empty")).to_contain_text("failed before an evaluation")
    expect(page.locator("#training-empty")).to_contain_text("recorded no episodes")
    screenshot(page, "run-failed.png")


def test_banner_when_the_server_goes_away_then_recovers(
    page, server, finished_always_run, screenshot
) -> None:
    """A run exists, so the runs view shows its table (not the empty state)."""
    page.goto(f"{server.base_url}/#/runs")
    expect(page.locator("#runs-table")).to_be_visible()
    page.route("**/api/**", lambda route: route.abort("connectionrefused"))
    page.route("**/healthz", lambda route: route.abort("connectionrefused"))
    page.evaluate(
        "() => window.dispatchEvent(new HashChangeEvent('hashchange'))"
    )  # re-render: refetch
    banner = page.locator("#server-banner")
    expect(banner).to_be_visible()
    expect(banner).to_contain_text("Cannot reach the server")
    screenshot(page, "server-gone.png")
    page.unroute("**/api/**")
    page.unroute("**/healthz")
    page.click("#server-retry")
    expect(banner).to_be_hidden()
    expect(page.locator("#runs-table")).to_be_visible()


def test_unknown_route_and_unknown_run(page, server) -> None:
    page.goto(f"{server.base_url}/#/nowhere")
    expect(page.locator("main")).to_contain_text("Page not found")
    page.goto(f"{server.base_url}/#/runs/999999")
    expect(page.locator("main")).to_contain_text("does not exist")


def test_frontend_helpers_in_the_browser(page, server) -> None:
    """The pure helpers behind the plots and the form, run in the page's own JS engine."""
    page.goto(f"{server.base_url}/#/runs")
    result = page.evaluate(
        """async () => {
          const stats = await import('/js/stats.js');
          const api = await import('/js/api.js');
          const methods = await import('/js/methods.js');
          const front = stats.paretoFront([
            {x: 0.5, y: 0.06, id: 'a'}, {x: 0.9, y: 0.05, id: 'b'},
            {x: 0.6, y: 0.07, id: 'dominated'}, {x: 0.2, y: 0.3, id: 'c'},
            {x: NaN, y: 0, id: 'nan'}]);
          const band = stats.meanStd([[1, 2, 3], [3, 4]], 2);
          return {
            front: front.map((p) => p.id),
            band,
            smoothedFirst: stats.smooth([10, 0], 0.9)[0],
            csv: stats.toCsv(['name', 'return'], [['=HYPERLINK("x")', -0.5], ['a,b', null]]),
            seeds: stats.parseNumberList('0-2, 5', {integers: true}),
            badList: (() => { try { stats.parseNumberList('1, x'); return 'accepted'; }
                              catch (e) { return e.message; } })(),
            columns: [
              {method: 'periodic[k5,rand20]', algorithm: 'periodic', baseline_setting: 'k5',
               method_family: 'periodic[rand20]', evaluation_protocol: 'x0+rand20'},
              {method: 'threshold[tracking_error=0.01]', algorithm: 'threshold',
               baseline_setting: 'tracking_error=0.01', method_family: 'threshold'},
              {method: 'ddqn[k-obs]', algorithm: 'ddqn', observation: 'k-obs'},
              {method: 'always', algorithm: 'always'},
            ].map((m) => methods.columnOf(m, true)),
            uncollapsed: methods.columnOf({method: 'periodic[k5]', algorithm: 'periodic',
                                           baseline_setting: 'k5', method_family: 'periodic'},
                                          false),
            parsed: (() => {
              methods.columnOf({method: 'ppo[k-obs,rand20]', algorithm: 'ppo',
                                observation: 'k-obs', evaluation_protocol: 'x0+rand20'}, false);
              const {algorithm, setting, arm} = methods.parseMethod('ppo[k-obs,rand20]');
              return {algorithm, setting, arm};  // a label seen in a record resolves
            })(),
            unseen: (() => { try { methods.parseMethod('never[seen]'); return 'parsed'; }
                             catch (e) { return e.message; } })(),
            fields: api.parseFieldErrors({detail: [
              {field: 'scenario.dt_s', loc: ['body', 'scenario', 'dt_s'], msg: 'too big'},
              {field: 'hyperparameters.batch_size',
               loc: ['body', 'hyperparameters', 'batch_size'], msg: 'must be >= 1'}]}),
          };
        }"""
    )
    assert result["front"] == ["c", "a", "b"]
    assert result["band"]["index"] == [0, 1]
    assert result["band"]["mean"] == [2, 3]
    assert abs(result["band"]["std"][0] - 2**0.5) < 1e-12
    assert result["smoothedFirst"] == 10  # debiased: the first point is not pulled towards 0
    assert result["csv"] == 'name,return\r\n"\'=HYPERLINK(""x"")",-0.5\r\n"a,b",\r\n'
    assert result["seeds"] == [0, 1, 2, 5]
    # a calibrated baseline's setting collapses away; experiment arms (k-obs, randN) never do
    assert result["columns"] == ["periodic[rand20]", "threshold", "ddqn[k-obs]", "always"]
    assert result["uncollapsed"] == "periodic[k5]"
    assert result["parsed"] == {"algorithm": "ppo", "setting": [], "arm": ["k-obs", "rand20"]}
    assert "never[seen]" in result["unseen"]  # labels are looked up, never taken apart
    assert "x" in result["badList"]
    assert result["fields"] == {
        "scenario.dt_s": "too big",
        "hyperparameters.batch_size": "must be >= 1",
    }


def test_submit_a_sweep_and_see_its_runs(page, server) -> None:
    page.goto(f"{server.base_url}/#/new")
    page.get_by_role("button", name="Sweep", exact=True).click()
    for box in page.locator("#sweep-algorithms input:checked").all():
        box.uncheck()
    page.check('#sweep-algorithms input[value="always"]')
    page.check('#sweep-algorithms input[value="periodic"]')
    page.fill('[id="f-sweep.rho_c"]', "0, 0.01")
    page.fill('[id="f-sweep.seeds"]', "x")
    page.click("#submit-run")  # rejected in the page: the seeds do not parse
    expect(page.locator('[data-field="sweep.seeds"] .field-error')).to_contain_text("x")
    page.fill('[id="f-sweep.seeds"]', "7")
    expect(page.locator("#run-count")).to_contain_text("2 algorithms × 2 ρ_c × 1 seed = 4 runs")
    page.fill("#f-name", "browser sweep")
    page.click("#advanced-scenario > summary")
    page.fill('[id="f-scenario.episode_duration_s"]', "2")
    with page.expect_response(
        lambda r: r.url.endswith("/api/sweeps") and r.request.method == "POST"
    ) as response:
        page.click("#submit-run")
    assert response.value.status == 201, response.value.text()
    sent = response.value.request.post_data_json
    assert sent["algorithms"] == ["always", "periodic"] and sent["rho_c"] == [0, 0.01]
    assert sent["seeds"] == [7] and sent["base"] == {"scenario": {"episode_duration_s": 2}}
    sweep_id = response.value.json()["sweep"]["id"]
    page.wait_for_url(re.compile(rf"#/runs\?sweep_id={sweep_id}$"))
    expect(page.locator("#runs-table tbody tr")).to_have_count(4)
    expect(page.locator("select[name=sweep]")).to_have_value(str(sweep_id))
    created = sorted(run["id"] for run in response.value.json()["runs"])
    page.click("#compare-sweep")
    page.wait_for_url(re.compile(r"#/compare\?ids="))
    assert sorted(int(x) for x in page.url.split("ids=")[1].split(",")) == created
    expect(page.locator("#compare-runs tbody tr")).to_have_count(4)


def test_reproduce_table_one_queues_then_resumes_the_sweep(page, idle_server, screenshot) -> None:
    """The panel calls POST /api/reproduce (as `empc reproduce`); a second submit resumes.

    On a server of its own with no worker: the sweep is new, and its runs stay queued.
    """
    server = idle_server
    planned = planned_runs("table1", "short", 1)
    page.goto(f"{server.base_url}/#/new?preset=table1")
    page.click('#reproduce-budget [data-budget="short"]')
    page.fill("#reproduce-seeds", "1")
    expect(page.locator("#submit-reproduce")).to_have_text(f"Queue {planned} runs")
    # More than a handful of runs: the panel asks first, and a "no" queues nothing.
    asked: list[str] = []

    def answer(accept: bool) -> None:
        def reply(dialog: Dialog) -> None:
            asked.append(dialog.message)
            dialog.accept() if accept else dialog.dismiss()

        page.once("dialog", reply)

    answer(False)
    page.click("#submit-reproduce")
    expect(page.locator("#submit-reproduce")).to_be_enabled()
    assert asked == [f"Queue {planned} runs of {GRIDS['table1'].title} (short budget)?"]
    assert run_total(server) == 0
    answer(True)
    with page.expect_response(
        lambda r: r.url.endswith("/api/reproduce") and r.request.method == "POST"
    ) as response:
        page.click("#submit-reproduce")
    assert response.value.status == 201, response.value.text()
    assert len(asked) == 2
    assert response.value.request.post_data_json == {
        "grid": "table1",
        "budget": "short",
        "seeds": 1,
    }
    created = response.value.json()
    sweep_id = created["sweep"]["id"]
    assert created["sweep"]["name"] == reproduce_sweep_name("table1", "short")
    assert len(created["created"]) == planned
    try:
        page.wait_for_url(re.compile(rf"#/runs\?sweep_id={sweep_id}$"))
        expect(page.locator(".toast").last).to_have_text(
            f"Sweep #{sweep_id}: {planned} runs queued"
        )
        expect(page.locator(".page-head .subtitle")).to_have_text(f"{planned} runs match")
        expect(page.locator("select[name=sweep]")).to_have_value(str(sweep_id))
        listed = httpx.get(
            f"{server.base_url}/api/runs", params={"sweep_id": sweep_id, "limit": 500}
        ).json()
        algorithms = {run["algorithm"] for run in listed["items"]}
        assert {"always", "periodic", "threshold", "ddqn", "ppo_lstm"} <= algorithms

        # Again: the dry run sees the sweep, the submit keeps every run and says so.
        page.goto(f"{server.base_url}/#/new?preset=table1")
        page.click('#reproduce-budget [data-budget="short"]')
        page.fill("#reproduce-seeds", "1")
        expect(page.locator("#reproduce-count")).to_have_text(
            f"Sweep #{sweep_id} exists: 0 new, 0 requeued, {planned} kept of {planned} runs."
        )
        expect(page.locator("#submit-reproduce")).to_have_text("Resume (nothing to queue)")
        screenshot(page, "new-run-reproduce-resume.png")
        with page.expect_response(
            lambda r: r.url.endswith("/api/reproduce") and r.request.method == "POST"
        ) as again:
            page.click("#submit-reproduce")
        assert again.value.status == 200
        assert again.value.json()["created"] == [] and again.value.json()["requeued"] == []
        page.wait_for_url(re.compile(rf"#/runs\?sweep_id={sweep_id}$"))
        expect(page.locator(".toast").last).to_have_text(
            f"Sweep #{sweep_id} resumed: 0 new, 0 requeued, {planned} kept"
        )

        # A rerun label: the same grid from scratch in a sweep of its own (counted, not queued).
        page.goto(f"{server.base_url}/#/new?preset=table1")
        page.click('#reproduce-budget [data-budget="short"]')
        page.fill("#reproduce-seeds", "1")
        with page.expect_response(
            lambda r: "dry_run=true" in r.url and "rerun" in (r.request.post_data or "")
        ) as counted:
            page.fill("#reproduce-rerun", " timing ")
        assert counted.value.request.post_data_json["rerun"] == "timing"
        expect(page.locator("#reproduce-sweep-name")).to_have_text(
            f"{reproduce_sweep_name('table1', 'short')}, rerun timing"
        )
        expect(page.locator("#reproduce-count")).to_have_text(
            f"{planned} runs will be queued (new sweep)."
        )
        expect(page.locator("#submit-reproduce")).to_have_text(f"Queue {planned} runs")
    finally:
        # Nothing runs them here; cancelled, they are not left queued either.
        for run_id in created["created"]:
            httpx.post(f"{server.base_url}/api/runs/{run_id}/cancel", timeout=10.0)
    statuses = {
        run["status"]
        for run in httpx.get(
            f"{server.base_url}/api/runs", params={"sweep_id": sweep_id, "limit": 500}
        ).json()["items"]
    }
    assert statuses == {"cancelled"}, statuses

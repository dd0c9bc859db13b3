"""The study pages in chromium: a finished study's list row, its four plotly charts holding data,
and the buttons that queue the best configuration as a run and as a sweep over N seeds."""

from __future__ import annotations

import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from playwright.sync_api import Page

from tests.browser.browser_helpers import wait_for_plot
from tests.browser.conftest import CHROMIUM_ARGS, Screenshot, browser, page, screenshot
from tests.browser.server_process import ServerProcess, start_server
from tests.studies.conftest import DOUBLE

__all__ = ["CHROMIUM_ARGS", "browser", "page", "screenshot"]

pytestmark = pytest.mark.browser

STUDY = {
    "name": "lr and gamma",
    "algorithm": "ddqn",
    "n_trials": 6,
    "parallel_trials": 2,
    "sampler": "random",
    "sampler_seed": 5,
    "pruner": "none",
    "config": {
        "total_steps": 500,
        "eval_every_episodes": 1,
        "scenario": {"episode_duration_s": 4.0},
    },
    "search_space": {
        "learning_rate": {"low": 1e-4, "high": 1e-1},
        "gamma": {"low": 0.9, "high": 0.999},
    },
}


@pytest.fixture(scope="module")
def study_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    yield from start_server(tmp_path_factory, env_extra={"EMPC_TEST_RUN_FUNCTION": DOUBLE})


def _completed_study(base_url: str) -> dict[str, Any]:
    response = httpx.post(f"{base_url}/api/studies", json=STUDY, timeout=30.0)
    assert response.status_code == 201, response.text
    study_id = response.json()["id"]
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        study = httpx.get(f"{base_url}/api/studies/{study_id}", timeout=10.0).json()
        if study["status"] == "completed":
            return dict(study)
        time.sleep(0.5)
    raise AssertionError(f"study {study_id} still {study['status']}: {study['trial_counts']}")


PARCOORDS_READY = """() => {
  const el = document.querySelector('#plot-study-parallel');
  return Boolean(el && Array.isArray(el.data) && el.data.length && el.data[0].dimensions);
}"""
PARCOORDS_JS = """() => {
  const el = document.querySelector('#plot-study-parallel');
  if (!el || !Array.isArray(el.data) || !el.data.length) return null;
  return el.data[0].dimensions.map((d) => [d.label, d.values.length]);
}"""


@pytest.mark.timeout(240)
def test_the_study_page_draws_its_charts_and_queues_the_best(
    study_server: ServerProcess, page: Page, screenshot: Screenshot
) -> None:
    base = study_server.base_url
    study = _completed_study(base)
    assert study["trial_counts"]["complete"] == 6 and study["importances"]
    page.goto(f"{base}/#/studies")
    row = page.locator(f"#studies-table tr[data-study-id='{study['id']}']")
    row.wait_for()
    assert "completed" in row.inner_text() and "6 / 6" in row.inner_text()
    row.locator("a").first.click()
    page.wait_for_url(f"**/#/studies/{study['id']}")
    # Optimisation history: the 6 complete trials, and the best-so-far line.
    history = wait_for_plot(page, "#plot-study-history", min_points=6)
    assert history == [6, 6]
    # Parameter importances: one bar per parameter.
    assert wait_for_plot(page, "#plot-study-importances", min_points=2) == [2]
    # Slice plots: one per parameter, 6 points each.
    for name in ("learning_rate", "gamma"):
        assert wait_for_plot(page, f".slice-plot[data-param='{name}']", min_points=6) == [6]
    # Parallel coordinates: the parameters (log10 for the log-scale one) and the objective.
    page.wait_for_function(PARCOORDS_READY)
    assert page.evaluate(PARCOORDS_JS) == [["log10 learning_rate", 6], ["gamma", 6], ["cost", 6]]
    assert page.locator("#study-trials tbody tr").count() == 6
    best = page.locator("#study-best-value").inner_text()
    assert best != "–"
    screenshot(page, "study.png")
    # The best configuration as a run ...
    with page.expect_response(
        lambda r: r.url.endswith("/api/runs") and r.request.method == "POST"
    ) as created:
        page.click("#queue-best-run")
    assert created.value.status == 201, created.value.text()
    run = created.value.json()
    assert (
        run["config"]["hyperparameters"]["learning_rate"] == study["best_params"]["learning_rate"]
    )
    page.wait_for_url(f"**/#/runs/{run['id']}")
    # ... and as a sweep over N seeds.
    page.goto(f"{base}/#/studies/{study['id']}")
    page.locator("#queue-best-sweep:not([disabled])").wait_for()
    page.fill("#best-sweep-seeds", "3")
    with page.expect_response(
        lambda r: r.url.endswith("/api/sweeps") and r.request.method == "POST"
    ) as sweep:
        page.click("#queue-best-sweep")
    assert sweep.value.status == 201, sweep.value.text()
    runs = sweep.value.json()["runs"]
    assert sorted(r["config"]["seed"] for r in runs) == [0, 1, 2]
    assert {r["config"]["hyperparameters"]["gamma"] for r in runs} == {
        study["best_params"]["gamma"]
    }

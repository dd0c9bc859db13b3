"""The run page shows where each attempt of a run ran (the Ray executor's placements)."""

from __future__ import annotations

from playwright.sync_api import expect

from db import queue
from db.engine import make_engine
from tests.browser.browser_helpers import submit_run

NODES = (("a" * 56, "10.0.0.7"), ("b" * 56, "10.0.0.8"))  # a node lost, then another


def test_the_run_page_lists_each_attempts_node(page, idle_server, screenshot) -> None:
    base = idle_server.base_url
    run_id = submit_run(base, {"algorithm": "always", "name": "on the cluster"})["id"]
    engine = make_engine(f"sqlite:///{idle_server.data_dir / 'empc.sqlite3'}")
    try:
        for attempt, (node_id, address) in enumerate(NODES, start=1):
            lease = queue.claim(engine, "ray:test", lease_s=60)
            assert lease is not None and lease.run_id == run_id and lease.attempt == attempt
            placement = {"executor": "ray", "node_id": node_id, "node_address": address}
            queue.record_placement(engine, lease, {"hostname": f"node-{attempt}"}, placement)
            if attempt == 1:
                queue.hand_back(engine, lease, "its Ray task was lost (NodeDiedError)")
    finally:
        engine.dispose()
    page.goto(f"{base}/#/runs/{run_id}")
    table = page.locator('[data-testid="placements"]')
    expect(table.locator("tbody tr")).to_have_count(2)
    rows = table.locator("tbody tr")
    expect(rows.nth(0)).to_contain_text("10.0.0.7")
    expect(rows.nth(0)).to_contain_text("aaaaaaaaaaaa")
    expect(rows.nth(1)).to_contain_text("10.0.0.8")
    expect(rows.nth(1)).to_contain_text("ray")
    expect(page.get_by_text("node-2")).to_be_visible()  # the node's own environment
    screenshot(page, "run-placements.png")

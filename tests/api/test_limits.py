"""``GET /api/limits``: the bounds the dashboard reads instead of copying them."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from backend.app import create_app
from db.engine import make_engine
from tests.api.conftest import make_settings


def test_limits_follow_the_configured_sweep_cap(data_dir: Path) -> None:
    settings = make_settings(data_dir, max_sweep_runs=7)
    engine = make_engine(settings.resolved_database_url)
    try:
        with TestClient(create_app(settings, engine)) as client:
            limits = client.get("/api/limits").json()
            assert limits["max_sweep_runs"] == 7
            # The cap served is the cap enforced: a sweep of 8 runs is refused.
            refused = client.post(
                "/api/sweeps",
                json={
                    "name": "too big",
                    "algorithms": ["always"],
                    "rho_c": [0.01],
                    "seeds": list(range(8)),
                },
            )
            assert refused.status_code == 403, refused.text
    finally:
        engine.dispose()


def test_limits_name_every_bound(client: TestClient) -> None:
    limits = client.get("/api/limits").json()
    assert limits == {
        "max_sweep_runs": 500,
        "max_grid_seeds": 100,
        "rerun_label_max_chars": 60,
        "max_evaluation_starts": 1000,
        "priority_limit": 1_000_000,
        "name_max_chars": 200,
        "notes_max_chars": 20_000,
    }

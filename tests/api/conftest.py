"""Fixtures of the API tests: a migrated SQLite file per test, the app, a client, stored runs."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine

from backend.app import create_app
from backend.settings import ServerSettings
from db import queue
from db.engine import make_engine, upgrade_to_head
from worker.config import RunConfig
from worker.config.sink import TRACE_FIELDS

TOKEN = "s3cret-token"


@pytest.fixture(scope="session")
def migrated_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One migrated database file, copied per test (migrations take a while)."""
    path = tmp_path_factory.mktemp("template") / "empc.sqlite3"
    engine = make_engine(f"sqlite:///{path}")
    upgrade_to_head(engine)
    with engine.connect() as connection:
        connection.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
    engine.dispose()
    return path


@pytest.fixture
def data_dir(tmp_path: Path, migrated_template: Path) -> Path:
    directory = tmp_path / "data"
    directory.mkdir()
    (directory / "empc.sqlite3").write_bytes(migrated_template.read_bytes())
    return directory


# The Host header of Starlette's TestClient (and of schemathesis in process), allowed here only:
# the product default is loopback names (tests/api/test_host_check.py).
TEST_CLIENT_HOST = "testserver"


def make_settings(data_dir: Path, **overrides: Any) -> ServerSettings:
    overrides.setdefault("allowed_hosts", [TEST_CLIENT_HOST])
    return ServerSettings(data_dir=data_dir, database_url=None, api_token=None, **overrides)


@pytest.fixture
def settings(data_dir: Path) -> ServerSettings:
    return make_settings(data_dir)


@pytest.fixture
def engine(settings: ServerSettings) -> Iterator[Engine]:
    engine = make_engine(settings.resolved_database_url)
    yield engine
    engine.dispose()


@pytest.fixture
def client(settings: ServerSettings, engine: Engine) -> Iterator[TestClient]:
    with TestClient(create_app(settings, engine)) as test_client:
        yield test_client


def config_dict(algorithm: str = "always", **fields: Any) -> dict[str, Any]:
    return RunConfig(algorithm=algorithm, **fields).model_dump(mode="json")


def sample_trace(steps: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(1, steps + 1) * 0.2
    arrays: dict[str, np.ndarray] = {}
    for name in TRACE_FIELDS:
        if name == "t":
            arrays[name] = t
        elif name in ("a", "solver_status", "steps_since_event"):
            arrays[name] = rng.integers(0, 2, steps)
        else:
            arrays[name] = np.sin(t) + 0.01 * rng.standard_normal(steps)
    return arrays


def store_finished_run(
    engine: Engine,
    *,
    algorithm: str = "always",
    rho_c: float = 0.01,
    seed: int = 0,
    episodes: int = 3,
    trace_steps: int = 100,
    summary: dict[str, float] | None = None,
    name: str = "",
    tags: tuple[str, ...] = (),
    evaluation: dict[str, Any] | None = None,
    evaluation_episodes: tuple[dict[str, Any], ...] = (),
    artifacts: tuple[dict[str, Any], ...] = (),
    **config_fields: Any,
) -> int:
    """Queue, claim and complete a run through the real queue, with episodes and a trace.

    ``evaluation``, ``evaluation_episodes`` and ``artifacts`` go to ``queue.complete``."""
    run_id = queue.enqueue(
        engine,
        config_dict(algorithm, rho_c=rho_c, seed=seed, **config_fields),
        name=name,
        tags=tags,
    )
    lease = claim_run(engine, run_id)
    batch = queue.MetricBatch(
        episodes=[
            {
                "episode": i,
                "env_step": 100 * (i + 1),
                "train_return": -1.0 / (i + 1),
                "A_f": 0.5,
                "E_mpc": 0.06,
                "length": 100,
            }
            for i in range(episodes)
        ],
        evaluations=[
            {
                "episode": episodes - 1,
                "env_step": 100 * episodes,
                "eval_return": -0.119,
                "cost": 0.119,
                "A_f": 0.594,
                "E_mpc": 0.059,
                "mpc_solves": 59,
                "mpc_time_s": 0.4,
            }
        ],
        traces=[(episodes - 1, sample_trace(trace_steps, seed))] if trace_steps else [],
        progress=1.0,
    )
    summary = summary or {
        "return": -0.119 - rho_c,
        "cost": 0.119 + rho_c,
        "A_f": 0.594,
        "E_mpc": 0.059,
        "mpc_solves": 59.0,
        "mpc_time_s": 0.4,
        "wall_time_s": 1.5,
    }
    queue.complete(
        engine,
        lease,
        summary,
        batch=batch,
        evaluation=evaluation,
        evaluation_episodes=evaluation_episodes,
        artifacts=artifacts,
    )
    return run_id


def claim_run(engine: Engine, run_id: int) -> queue.Lease:
    """Claim ``run_id`` (it must be queued)."""
    lease = queue.claim(engine, "test-worker", lease_s=60.0, run_id=run_id)
    assert lease is not None and lease.run_id == run_id
    return lease


@pytest.fixture
def settings_fast_sse(data_dir: Path, engine: Engine) -> Iterator[TestClient]:
    """A client whose event streams poll every 20 ms (so live tests stay quick)."""
    settings = make_settings(data_dir, sse_poll_interval_s=0.02)
    with TestClient(create_app(settings, engine)) as test_client:
        yield test_client


# --- a trained run: its final evaluation and checkpoints (tests/api and tests/store) ----------

EVALUATION = {
    "action_selection": "greedy",
    "stale_prediction": "freeze",
    "summary_sets": ["test"],
    "starts_seed": 0,
    "models": {
        "final": {
            "test": {"n": 3.0, "cost": 0.21, "cost_std": 0.01, "cost_median": 0.2, "A_f": 0.5,
                     "E_mpc": 0.06, "outcome_ok": 2.0, "outcome_off_path": 1.0,
                     "outcome_left_band": 0.0},
        },
        "best": {"test": {"n": 3.0, "cost": 0.3, "outcome_ok": 3.0}},
    },
}  # fmt: skip
SUMMARY = {
    "return": -0.21, "cost": 0.21, "A_f": 0.5, "E_mpc": 0.06, "mpc_solves": 50.0,
    "mpc_time_s": 0.3, "wall_time_s": 4.0, "cost_std": 0.01, "A_f_std": 0.0, "E_mpc_std": 0.0,
    "outcome_ok": 2.0, "outcome_off_path": 1.0, "outcome_left_band": 0.0,
    "validation_cost": 0.25, "best_cost": 0.3, "best_A_f": 0.4, "best_E_mpc": 0.07,
    "guard_solves": 0.0,
}  # fmt: skip


def evaluated(model: str, set_name: str, index: int, cost: float = 0.2) -> dict[str, Any]:
    return {"model": model, "set": set_name, "index": index, "return_": -cost, "cost": cost,
            "A_f": 0.5, "E_mpc": 0.06, "mpc_solves": 50, "mpc_time_s": 0.3, "length": 100,
            "outcome": "ok" if cost < 1 else "off_path"}  # fmt: skip


EPISODES = tuple(
    [evaluated("final", "test", i, 0.2 + i / 100) for i in range(3)]
    + [evaluated("best", "test", i, 0.3) for i in range(3)]
)


def trained_run(
    engine: Engine,
    data_dir: Path,
    *,
    algorithm: str = "ddqn",
    kinds: tuple[str, ...] = ("final", "best"),
    write_files: bool = True,
    seed: int = 0,
    **fields: Any,
) -> int:
    """A succeeded learned run with its final evaluation and checkpoint files."""
    artifacts = []
    for kind in kinds:
        relative = Path("artifacts") / f"run-s{seed}" / "attempt-1" / f"{kind}.zip"
        if write_files:
            (data_dir / relative).parent.mkdir(parents=True, exist_ok=True)
            (data_dir / relative).write_bytes(b"weights")
        artifacts.append({"kind": kind, "path": str(relative), "size_bytes": 7, "sha256": "0" * 64})
    return store_finished_run(
        engine,
        algorithm=algorithm,
        seed=seed,
        summary=SUMMARY,
        evaluation=EVALUATION,
        evaluation_episodes=EPISODES,
        artifacts=tuple(artifacts),
        **fields,
    )

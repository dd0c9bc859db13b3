"""The OpenAPI document is the exact contract: schemathesis, with every check, finds nothing.

What ``schemathesis run --checks all`` runs, against the app in process: the examples, coverage
(boundaries, missing and undeclared parts, undeclared methods), fuzzing (valid and invalid
requests) and stateful (chained through the responses) phases, and every check on every
response: no 5xx; only documented status codes, content types, headers and bodies; valid
requests accepted (2xx, or 404/409 for rows that do not exist or do not allow it); invalid ones
refused; 405 with ``Allow`` for undeclared methods; auth enforced exactly as declared; a deleted
run is gone. Twice: without a token (the security scheme is optional), and with one (required,
mutating operations only, examples and fuzzing: every request is probed without and with a
wrong token). The event stream is left out: for a run that never
finishes it would (correctly) stream forever.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import schemathesis
from schemathesis.config import SchemathesisConfig
from schemathesis.engine import Status, events
from sqlalchemy import Engine

from backend.app import create_app
from tests.api.conftest import make_settings, store_finished_run, trained_run

TOKEN = "property-token"
# Grids above this many runs are refused (403, a documented answer; the sweep and reproduce tests
# of tests/api cover accepted ones). At the default 500 the stateful phase submits the
# same valid 108-run sweep hundreds of times (83,000 runs, a 370 MB database that every later
# list and CSV request reads): minutes of this test's time spent inserting rows.
MAX_SWEEP_RUNS = 4
SKIPPED_PATHS = ("/api/runs/{run_id}/events",)


def _run(
    app: Any, *, examples: int, headers: dict[str, str] | None = None, every_phase: bool = True
) -> Any:
    phases = {} if every_phase else {name: {"enabled": False} for name in ("coverage", "stateful")}
    config = SchemathesisConfig.from_dict(
        {
            "seed": 1,
            "cache": {"enabled": False},  # every run from scratch, and no .schemathesis/ dir
            # Planning a grid (POST /api/reproduce) takes seconds on a busy 2-core machine; the
            # default 10 s would report a slow machine as an error of the API.
            "request-timeout": 60,
            "generation": {"max-examples": examples, "deterministic": True},
            "phases": phases,
            # No schema says "a gzip tar with a valid manifest": a schema-valid body (any bytes)
            # is rightly refused with 422; tests/api/test_bundles_api.py covers valid bundles.
            "operations": [
                {
                    "include-path": "/api/import",
                    "include-method": "POST",
                    "checks": {"positive_data_acceptance": {"enabled": False}},
                },
                # A study's search space is checked against its algorithm's hyperparameters
                # (names, own bounds, low <= high): rules of one algorithm's model that the
                # schema of the body does not state; tests/studies covers valid studies.
                {
                    "include-path": "/api/studies",
                    "include-method": "POST",
                    "checks": {"positive_data_acceptance": {"enabled": False}},
                },
                # Schemathesis's link inference feeds a run's nullable sweep_id (a run outside any
                # sweep) into the sweep's path as the string "None", which is rightly refused (422);
                # tests/api/test_curate.py covers renaming a sweep that exists.
                {
                    "include-path": "/api/sweeps/{sweep_id}",
                    "include-method": "PATCH",
                    "checks": {"positive_data_acceptance": {"enabled": False}},
                },
                # The app here has no published export (EMPC_PUBLISHED_RESULTS_DIR unset), so
                # the restore answers its documented 404: restoring the 513 runs would make
                # every later list and CSV request read them; tests/api/test_published_results.py
                # covers the restore.
                {
                    "include-path": "/api/published-results",
                    "include-method": "POST",
                    "checks": {"positive_data_acceptance": {"enabled": False}},
                },
            ],
            **({"headers": headers} if headers else {}),
        }
    )
    return schemathesis.openapi.from_asgi("/openapi.json", app, config=config)


def _findings(schema: Any) -> tuple[list[str], int]:
    """(failures and errors, operations tested)."""
    found: dict[tuple[str, str, str], str] = {}
    labels: set[str] = set()
    for event in schemathesis.engine.from_schema(schema).execute():
        if isinstance(event, events.ScenarioFinished):
            labels.add(event.recorder.label)
            for case_id, nodes in event.recorder.checks.items():
                for node in nodes:
                    if node.status != Status.FAILURE or node.failure_info is None:
                        continue
                    failure = node.failure_info.failure
                    key = (event.recorder.label, node.name, str(failure.title))
                    response = event.recorder.interactions.get(case_id)
                    answer = response.response if response is not None else None
                    found.setdefault(
                        key,
                        f"{' | '.join(key)}\n{failure.message}\n{node.failure_info.code_sample}"
                        + (f"\n-> {answer.status_code} {answer.content[:300]!r}" if answer else ""),
                    )
        elif isinstance(event, events.NonFatalError):
            found.setdefault((event.label, "error", ""), f"{event.label}: {event.value!r}")
        elif isinstance(event, events.FatalError):
            found.setdefault(("engine", "fatal", ""), repr(event.exception))
    return list(found.values()), len(labels)


@pytest.fixture
def stored_runs(engine: Engine, data_dir: Path) -> None:
    """Ids 1-3: finished baselines; 4: a trained run that can be re-evaluated and cloned."""
    for seed in range(3):
        store_finished_run(engine, seed=seed, trace_steps=300)
    trained_run(engine, data_dir, seed=7)


@pytest.mark.timeout(1200)  # a hang guard: beside the other test process it takes minutes
@pytest.mark.usefixtures("stored_runs")
def test_schemathesis_finds_nothing(data_dir: Path, engine: Engine) -> None:
    settings = make_settings(data_dir, max_sweep_runs=MAX_SWEEP_RUNS, published_results_dir=None)
    app = create_app(settings, engine)
    schema = _run(app, examples=10).exclude(path=list(SKIPPED_PATHS))
    failures, scenarios = _findings(schema)
    assert failures == [], "\n\n".join(failures)
    assert scenarios >= 25  # every operation, and the stateful scenarios


@pytest.mark.timeout(480)
@pytest.mark.usefixtures("stored_runs")
def test_with_a_token_mutations_require_it(data_dir: Path, engine: Engine) -> None:
    settings = make_settings(
        data_dir, max_sweep_runs=MAX_SWEEP_RUNS, published_results_dir=None
    ).model_copy(update={"api_token": TOKEN})
    app = create_app(settings, engine)
    document = app.openapi()
    mutating = [
        op for path in document["paths"].values() for method, op in path.items()
        if method in ("post", "patch", "delete")
    ]  # fmt: skip
    assert mutating and all(op["security"] == [{"bearer": []}] for op in mutating)
    assert all("401" in op["responses"] for op in mutating)
    schema = _run(app, examples=5, headers={"Authorization": f"Bearer {TOKEN}"}, every_phase=False)
    # The event stream stays open until its request times out (60 s per call): excluded here
    # as in the test above (it was reached through the links of the mutations' responses).
    schema = schema.include(method=["POST", "PATCH", "DELETE"]).exclude(path=list(SKIPPED_PATHS))
    failures, _ = _findings(schema)
    assert failures == [], "\n\n".join(failures)


def test_without_a_token_auth_is_optional(data_dir: Path, engine: Engine) -> None:
    document = create_app(make_settings(data_dir), engine).openapi()
    assert document["components"]["securitySchemes"]["bearer"]["scheme"] == "bearer"
    for path in document["paths"].values():
        for method, operation in path.items():
            assert all(p["in"] != "header" or p["name"].lower() != "authorization"
                       for p in operation.get("parameters", []))  # fmt: skip
            if method in ("post", "patch", "delete"):
                assert operation["security"] == [{}, {"bearer": []}]
                assert "401" not in operation["responses"]
            else:
                assert "security" not in operation

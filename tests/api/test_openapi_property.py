"""Property test of the OpenAPI document: generated requests (valid and not) never get a 5xx.

Bounded: ``EXAMPLES_PER_OPERATION`` valid and as many invalid examples for each of the ~16
operations. The event stream is left out: for a run that never finishes it would (correctly)
stream forever.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from schemathesis.core.result import Ok
from sqlalchemy import Engine

from backend.app import create_app
from tests.api.conftest import make_settings, store_finished_run

EXAMPLES_PER_OPERATION = 10
SKIPPED_PATHS = ("/api/runs/{run_id}/events",)


@pytest.mark.timeout(170)
@pytest.mark.parametrize("mode", list(schemathesis.GenerationMode), ids=lambda m: m.value)
def test_no_server_errors(
    data_dir: Path, engine: Engine, mode: schemathesis.GenerationMode
) -> None:
    # Stored runs with ids 1-3 give generated ids a chance to hit real rows.
    for seed in range(3):
        store_finished_run(engine, seed=seed, trace_steps=300)
    app = create_app(make_settings(data_dir), engine)
    schema = schemathesis.openapi.from_asgi("/openapi.json", app)
    failures: list[str] = []
    operations = 0
    for result in schema.get_all_operations():
        assert isinstance(result, Ok), f"invalid operation in the OpenAPI document: {result}"
        operation = result.ok()
        if operation.path in SKIPPED_PATHS:
            continue
        operations += 1

        @settings(
            max_examples=EXAMPLES_PER_OPERATION,
            deadline=None,
            suppress_health_check=list(HealthCheck),
            derandomize=True,
            database=None,
        )
        @given(case=operation.as_strategy(generation_mode=mode))
        def check(case: schemathesis.Case) -> None:
            response = case.call()
            if response.status_code >= 500:
                failures.append(f"{case.method} {case.formatted_path} {case.query} {case.body!r}"
                                f" -> {response.status_code} {response.text[:300]}")  # fmt: skip

        try:
            check()
        except Unsatisfiable:  # nothing to get wrong (e.g. no parameters in negative mode)
            continue
    assert operations >= 15
    assert failures == []

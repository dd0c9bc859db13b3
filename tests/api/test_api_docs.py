"""docs/api.md against /openapi.json: every documented operation exists, and every operation of
the document is documented (a method and path in backticks, e.g. `GET /api/runs/{id}`).

Path parameters are compared by position, not name (the docs write ``{id}``, the document
``{run_id}``); a query string after the path is left out.
"""

from __future__ import annotations

import re
from pathlib import Path

from fastapi.testclient import TestClient

ROOT = Path(__file__).resolve().parents[2]
METHODS = ("GET", "POST", "PUT", "PATCH", "DELETE")
# `GET /api/runs/{id}/trace?episode=last`: the method, then the path up to a query or the end.
MENTION = re.compile(rf"`({'|'.join(METHODS)}) (/[^`?\s]*)[^`]*`")
Operation = tuple[str, str]


def _normalized(method: str, path: str) -> Operation:
    return method.upper(), re.sub(r"\{[^}]*\}", "{}", path)


def documented_operations(text: str) -> set[Operation]:
    return {_normalized(method, path) for method, path in MENTION.findall(text)}


def served_operations(client: TestClient) -> set[Operation]:
    paths = client.get("/openapi.json").json()["paths"]
    return {_normalized(method, path) for path, item in paths.items() for method in item}


def test_api_md_documents_exactly_the_operations_of_the_openapi_document(
    client: TestClient,
) -> None:
    documented = documented_operations((ROOT / "docs" / "api.md").read_text())
    served = served_operations(client)
    assert len(served) > 30
    assert sorted(documented - served) == [], "docs/api.md documents operations the API lacks"
    assert sorted(served - documented) == [], "operations of /openapi.json missing in docs/api.md"


def test_the_mention_pattern_reads_methods_paths_and_parameters() -> None:
    text = (
        "`GET /api/runs/{id}/trace?episode=last&fields=a,b`, `DELETE /api/sweeps/{id}?force=false`"
    )
    assert documented_operations(text) == {
        ("GET", "/api/runs/{}/trace"),
        ("DELETE", "/api/sweeps/{}"),
    }

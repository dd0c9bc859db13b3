"""GET /api/export and POST /api/import: a bundle from one server into another's fresh database,
the status codes of bad requests and bad bundles, and the upload's own size limit."""

from __future__ import annotations

import hashlib
import io
import json
import tarfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine

from backend.app import create_app
from db import queue
from db.bundles import head_revision
from db.engine import make_engine
from tests.api.conftest import (
    SUMMARY,
    TOKEN,
    claim_run,
    config_dict,
    make_settings,
    store_finished_run,
    trained_run,
)

GZIP = {"Content-Type": "application/gzip"}


@pytest.fixture
def other_dir(tmp_path: Path, migrated_template: Path) -> Path:
    directory = tmp_path / "other"
    directory.mkdir()
    (directory / "empc.sqlite3").write_bytes(migrated_template.read_bytes())
    return directory


@pytest.fixture
def other_engine(other_dir: Path) -> Iterator[Engine]:
    engine = make_engine(f"sqlite:///{other_dir / 'empc.sqlite3'}")
    yield engine
    engine.dispose()


@pytest.fixture
def other(other_dir: Path, other_engine: Engine) -> Iterator[TestClient]:
    """A second server with its own (empty) database and data directory."""
    with TestClient(create_app(make_settings(other_dir), other_engine)) as test_client:
        yield test_client


def _bundle(client: TestClient, query: str) -> bytes:
    response = client.get(f"/api/export?{query}")
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "application/gzip"
    assert response.headers["content-disposition"].startswith("attachment;")
    assert "content-encoding" not in response.headers
    return response.content


def _rebuilt(data: bytes, member: str, content: bytes, *, reseal: bool) -> bytes:
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        members = {m.name: tar.extractfile(m).read() for m in tar if m.isfile()}  # type: ignore[union-attr]
    members[member] = content
    if reseal:
        manifest = json.loads(members["manifest.json"])
        manifest["members"] = {
            name: {"sha256": hashlib.sha256(body).hexdigest(), "size": len(body)}
            for name, body in members.items()
            if name != "manifest.json"
        }
        members["manifest.json"] = json.dumps(manifest).encode()
    buffer = io.BytesIO()
    with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
        for name, body in members.items():
            info = tarfile.TarInfo(name)
            info.size = len(body)
            tar.addfile(info, io.BytesIO(body))
    return buffer.getvalue()


def test_a_bundle_goes_from_one_server_into_another(
    client: TestClient,
    engine: Engine,
    data_dir: Path,
    other: TestClient,
    other_dir: Path,
    other_engine: Engine,
) -> None:
    trained = trained_run(engine, data_dir, seed=1)
    baseline = store_finished_run(engine, seed=2)
    store_finished_run(other_engine, seed=3)  # ids shift in the other database
    data = _bundle(client, f"ids={trained},{baseline}")

    response = other.post("/api/import", content=data, headers=GZIP)
    assert response.status_code == 200, response.text
    summary = response.json()
    assert summary["runs_imported"] == [2, 3] and summary["runs_present"] == []
    assert summary["run_ids"] == {str(trained): 2, str(baseline): 3}
    assert summary["sweeps_created"] == [] and summary["files_written"] == 2
    assert summary["schema_version"] == head_revision()

    original, imported = client.get(f"/api/runs/{trained}").json(), other.get("/api/runs/2").json()
    assert imported["summary"] == original["summary"] == SUMMARY
    for key in ("config", "evaluation", "tags", "status", "attempt", "name", "method"):
        assert imported[key] == original[key], key
    for path in ("episodes", "trace?episode=last", "evaluation_episodes.csv"):
        left = client.get(f"/api/runs/{trained}/{path}")
        right = other.get(f"/api/runs/2/{path}")
        assert left.status_code == right.status_code == 200, path
        if path.endswith(".csv"):
            assert right.text.replace("\n2,", "\n1,") == left.text
        else:
            assert {**right.json(), "run_id": 1} == {**left.json(), "run_id": 1}, path
    artifacts = other.get("/api/runs/2/artifacts").json()
    assert [a["kind"] for a in artifacts] == ["final", "best"]
    download = other.get(artifacts[0]["url"])
    assert download.status_code == 200 and download.content == b"weights"
    assert (other_dir / "artifacts" / "imported").is_dir()

    again = other.post("/api/import", content=data, headers=GZIP)
    assert again.status_code == 200
    assert again.json()["runs_imported"] == [] and again.json()["runs_present"] == [2, 3]
    assert other.get("/api/runs").json()["total"] == 3


def test_a_sweep_exports_by_id_and_without_files(
    client: TestClient, engine: Engine, data_dir: Path, other: TestClient
) -> None:
    sweep_id, run_ids = queue.enqueue_sweep(
        engine, "grid", {"seeds": [0, 1]}, [config_dict(seed=0), config_dict(seed=1)]
    )
    for run_id in run_ids:
        queue.complete(engine, claim_run(engine, run_id), {"cost": 0.2, "return": -0.2})
    data = _bundle(client, f"sweep_id={sweep_id}&without_files=true")
    response = other.post("/api/import", content=data)
    assert response.status_code == 200, response.text
    assert response.json()["sweeps_created"] == [1]
    sweep = other.get("/api/sweeps/1").json()
    assert sweep["name"] == "grid" and sweep["run_ids"] == [1, 2]


def test_export_refuses_unfinished_unknown_and_unselected_runs(
    client: TestClient, engine: Engine
) -> None:
    finished = store_finished_run(engine)
    queued = queue.enqueue(engine, config_dict(seed=4))
    response = client.get(f"/api/export?ids={finished},{queued}")
    assert response.status_code == 409
    assert f"{queued} (queued)" in response.json()["detail"]
    skipped = client.get(f"/api/export?ids={finished},{queued}&skip_unfinished=true")
    assert skipped.status_code == 200
    with tarfile.open(fileobj=io.BytesIO(skipped.content)) as tar:
        manifest = json.load(tar.extractfile("manifest.json"))  # type: ignore[arg-type]
    assert manifest["skipped_runs"] == {str(queued): "queued"} and manifest["counts"]["runs"] == 1

    assert client.get("/api/export?ids=999").status_code == 404
    assert "999" in client.get("/api/export?ids=999").json()["detail"]
    assert client.get("/api/export?sweep_id=5").status_code == 404
    for query in ("", "?ids=1&sweep_id=1", "?without_files=true", "?ids=1,x", "?idz=1"):
        response = client.get(f"/api/export{query}")
        assert response.status_code == 422, query
        assert response.json()["detail"][0]["loc"][0] == "query"


def test_bad_bundles_are_422_naming_the_member_and_write_nothing(
    client: TestClient, engine: Engine, data_dir: Path, other: TestClient, other_dir: Path
) -> None:
    data = _bundle(client, f"ids={trained_run(engine, data_dir, seed=1)}")
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        manifest = json.load(tar.extractfile("manifest.json"))  # type: ignore[arg-type]
        runs_json = tar.extractfile("runs.json").read()  # type: ignore[union-attr]
    newer = json.dumps({**manifest, "schema_version": "9999"}).encode()
    cases = [
        (b"not a bundle", ["body"], "gzip-compressed tar"),
        (
            _rebuilt(data, "runs.json", runs_json.replace(b"0.21", b"0.01"), reseal=False),
            ["body", "runs.json"],
            "checksum",
        ),
        (_rebuilt(data, "manifest.json", newer, reseal=False), ["body", "manifest.json",
                                                                "schema_version"], "newer"),
        (_rebuilt(data, "../up.json", b"{}", reseal=True), ["body", "../up.json"], ".."),
    ]  # fmt: skip
    for body, loc, words in cases:
        response = other.post("/api/import", content=body, headers=GZIP)
        assert response.status_code == 422, response.text
        (error,) = response.json()["detail"]
        assert error["loc"] == loc and words in error["msg"], error
    assert other.get("/api/runs").json()["total"] == 0
    assert not (other_dir / "artifacts").exists()
    assert not (other_dir.parent / "up.json").exists()


def test_the_upload_has_its_own_size_limit(
    data_dir: Path, engine: Engine, other_dir: Path, other_engine: Engine
) -> None:
    settings = make_settings(other_dir, api_bundle_max_bytes=3 * 2**20)
    with TestClient(create_app(settings, other_engine)) as other:
        # Above the general 1 MiB body limit but within the bundle limit: read, and refused
        # as not a bundle.
        response = other.post("/api/import", content=b"x" * (2 * 2**20), headers=GZIP)
        assert response.status_code == 422
        too_large = other.post("/api/import", content=b"x" * (3 * 2**20 + 1), headers=GZIP)
        assert too_large.status_code == 413
        assert "detail" in too_large.json()
        # Other routes keep the general limit.
        assert other.post("/api/runs", content=b"x" * (2 * 2**20)).status_code == 413


def test_importing_needs_the_token_when_one_is_set(other_dir: Path, other_engine: Engine) -> None:
    settings = make_settings(other_dir).model_copy(update={"api_token": TOKEN})
    with TestClient(create_app(settings, other_engine)) as other:
        assert other.post("/api/import", content=b"x").status_code == 401
        authorised = other.post(
            "/api/import", content=b"x", headers={"Authorization": f"Bearer {TOKEN}"}
        )
        assert authorised.status_code == 422

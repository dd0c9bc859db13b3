"""Compression (gzip of static files, JSON and CSV; never of server-sent events) and conditional
requests (a finished run's data: strong ETag and 304; a live run's: never stale)."""

from __future__ import annotations

import asyncio
import gzip
import zlib
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import Engine
from starlette.types import ASGIApp, Message

from backend.app import create_app
from backend.caching import etag_matches
from backend.compression import GZIP_MINIMUM_BYTES, accepts_gzip, gzip_etag
from backend.static_files import plotly_bundle_path
from db import queue
from tests.api.conftest import (
    claim_run,
    config_dict,
    make_settings,
    sample_trace,
    store_finished_run,
    trained_run,
)

GZIP = {"Accept-Encoding": "gzip"}
IDENTITY = {"Accept-Encoding": "identity"}
EPISODE = {"episode": 0, "env_step": 10, "train_return": -1.0, "A_f": 1.0, "E_mpc": 1.0,
           "length": 10}  # fmt: skip


def wire_bytes(response: Any) -> int:
    """Bytes of the body as sent (before httpx decoded it)."""
    return int(response.num_bytes_downloaded)


def run_data_paths(run_id: int) -> list[str]:
    return [
        f"/api/runs/{run_id}",
        f"/api/runs/{run_id}/episodes",
        f"/api/runs/{run_id}/trace?max_points=500",
        f"/api/runs/{run_id}/log",
        f"/api/runs/{run_id}/artifacts",
    ]


# --- compression ---------------------------------------------------------------------------


@pytest.mark.parametrize("path", ["/", "/js/app.js", "/css/app.css"])
def test_dashboard_files_are_gzipped_and_revalidate(client: TestClient, path: str) -> None:
    plain = client.get(path, headers=IDENTITY)
    zipped = client.get(path, headers=GZIP)
    assert plain.headers.get("content-encoding") is None
    assert zipped.headers["content-encoding"] == "gzip"
    assert "accept-encoding" in zipped.headers["vary"].lower()
    assert zipped.content == plain.content  # httpx decoded it
    assert wire_bytes(zipped) < wire_bytes(plain) / 2
    assert zipped.headers["cache-control"] == plain.headers["cache-control"] == "no-cache"
    # Two bodies, two strong tags; each revalidates as itself.
    assert zipped.headers["etag"] == gzip_etag(plain.headers["etag"]) != plain.headers["etag"]
    for headers, tag in ((GZIP, zipped.headers["etag"]), (IDENTITY, plain.headers["etag"])):
        again = client.get(path, headers={**headers, "If-None-Match": tag})
        assert again.status_code == 304 and again.content == b""
        assert again.headers["etag"] == tag


def test_plotly_is_sent_gzipped_once_compressed(client: TestClient) -> None:
    bundle = plotly_bundle_path()
    assert bundle is not None
    raw = bundle.read_bytes()
    zipped = client.get("/vendor/plotly.min.js", headers=GZIP)
    assert zipped.status_code == 200 and zipped.headers["content-encoding"] == "gzip"
    assert zipped.content == raw
    assert wire_bytes(zipped) < len(raw) / 2.5  # 4.8 MB -> about 1.5 MB
    assert zipped.headers["cache-control"] == "public, max-age=86400"
    assert zipped.headers["vary"] == "Accept-Encoding"
    plain = client.get("/vendor/plotly.min.js", headers=IDENTITY)
    assert plain.headers.get("content-encoding") is None and wire_bytes(plain) == len(raw)
    assert zipped.headers["etag"] == gzip_etag(plain.headers["etag"])
    again = client.get(
        "/vendor/plotly.min.js", headers={**GZIP, "If-None-Match": zipped.headers["etag"]}
    )
    assert again.status_code == 304 and again.headers["etag"] == zipped.headers["etag"]
    # A range is a slice of the identity body.
    part = client.get("/vendor/plotly.min.js", headers={**GZIP, "Range": "bytes=0-99"})
    assert part.status_code == 206 and part.content == raw[:100]
    assert part.headers.get("content-encoding") is None


def test_json_is_gzipped_above_the_minimum_size(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine, trace_steps=3000)
    trace = client.get(f"/api/runs/{run_id}/trace", headers=GZIP)
    assert trace.headers["content-encoding"] == "gzip"
    assert trace.headers["content-type"] == "application/json"
    plain = client.get(f"/api/runs/{run_id}/trace", headers=IDENTITY)
    assert trace.json() == plain.json()
    assert wire_bytes(trace) < wire_bytes(plain) / 2
    small = client.get("/healthz", headers=GZIP)
    assert len(small.content) < GZIP_MINIMUM_BYTES
    assert small.headers.get("content-encoding") is None  # gzip would not save a packet


def _asgi_get(
    app: ASGIApp, path: str, headers: dict[str, str], until: bytes = b""
) -> list[Message]:
    """The ASGI messages a GET sends (stopping after a body chunk containing ``until``)."""
    target, _, query = path.partition("?")
    scope = {
        "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "GET",
        "scheme": "http", "path": target, "raw_path": target.encode(),
        "query_string": query.encode(), "root_path": "", "client": ("127.0.0.1", 5000),
        "server": ("127.0.0.1", 80),
        "headers": [(k.lower().encode(), v.encode()) for k, v in {"Host": "127.0.0.1", **headers}.items()],
    }  # fmt: skip
    messages: list[Message] = []

    async def main() -> None:
        got_request = False
        done = asyncio.Event()

        async def receive() -> Message:
            nonlocal got_request
            if not got_request:
                got_request = True
                return {"type": "http.request", "body": b"", "more_body": False}
            await done.wait()
            return {"type": "http.disconnect"}

        async def send(message: Message) -> None:
            messages.append(message)
            if until and message["type"] == "http.response.body" and until in message["body"]:
                done.set()

        async def call() -> None:
            await app(scope, receive, send)

        task = asyncio.create_task(call())
        finished = asyncio.create_task(done.wait())
        await asyncio.wait({task, finished}, timeout=30, return_when=asyncio.FIRST_COMPLETED)
        done.set()
        task.cancel()
        await asyncio.gather(task, finished, return_exceptions=True)

    asyncio.run(main())
    return messages


def test_streaming_csv_stays_streaming_when_gzipped(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine, trace_steps=3000)  # 3000 rows: 6 chunks of 500 and a rest
    messages = _asgi_get(client.app, f"/api/runs/{run_id}/trace.csv", GZIP)
    start, *bodies = messages
    headers = {k.decode(): v.decode() for k, v in start["headers"]}
    assert start["status"] == 200 and headers["content-encoding"] == "gzip"
    assert "content-length" not in headers and headers["content-type"].startswith("text/csv")
    chunks = [m["body"] for m in bodies if m["body"]]
    assert len(chunks) >= 6  # sent as it is written, not gathered first
    assert all(m.get("more_body") for m in bodies[:-1]) and not bodies[-1].get("more_body")
    text = gzip.decompress(b"".join(chunks)).decode()
    assert text == client.get(f"/api/runs/{run_id}/trace.csv", headers=IDENTITY).text
    assert len(text.splitlines()) == 3001
    # Each chunk is flushed: what arrived so far decodes, so a client sees rows as they come.
    partial = zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(b"".join(chunks[:2])).decode()
    assert text.startswith(partial) and partial.count("\r\n") >= 500


def test_runs_csv_is_gzipped(client: TestClient, engine: Engine) -> None:
    for seed in range(3):
        store_finished_run(engine, seed=seed)
    zipped = client.get("/api/runs.csv", headers=GZIP)
    assert zipped.headers["content-encoding"] == "gzip"
    assert zipped.text == client.get("/api/runs.csv", headers=IDENTITY).text


def test_server_sent_events_are_never_compressed(data_dir: Path, engine: Engine) -> None:
    app = create_app(make_settings(data_dir, sse_poll_interval_s=0.02), engine)
    run_id = queue.enqueue(engine, config_dict())
    lease = claim_run(engine, run_id)
    queue.write_batch(engine, lease, queue.MetricBatch(episodes=[EPISODE]), lease_s=60)
    # A live run: the stream stays open; its first events arrive as plain text right away.
    messages = _asgi_get(app, f"/api/runs/{run_id}/events", GZIP, until=b"event: run")
    start, *bodies = messages
    headers = {k.decode(): v.decode() for k, v in start["headers"]}
    assert headers["content-type"].startswith("text/event-stream")
    assert "content-encoding" not in headers and headers["cache-control"] == "no-cache"
    text = b"".join(m["body"] for m in bodies).decode()
    assert text.startswith("event: episode") and "event: run" in text
    assert all(m.get("more_body") for m in bodies)  # still open when the test stopped reading


# --- conditional requests ------------------------------------------------------------------


def test_a_finished_runs_trace_answers_304(client: TestClient, engine: Engine) -> None:
    run_id = store_finished_run(engine, trace_steps=3000)
    first = client.get(f"/api/runs/{run_id}/trace", headers=IDENTITY)
    tag = first.headers["etag"]
    assert tag.startswith('"run') and not tag.startswith("W/")  # strong
    assert first.headers["cache-control"] == "no-cache"
    again = client.get(f"/api/runs/{run_id}/trace", headers={**IDENTITY, "If-None-Match": tag})
    assert again.status_code == 304 and again.content == b""
    assert again.headers["etag"] == tag and again.headers["cache-control"] == "no-cache"
    # If-None-Match lists and weak forms compare weakly; another tag is a full answer.
    for header in (f'"x", {tag}', f"W/{tag}", "*"):
        hit = client.get(f"/api/runs/{run_id}/trace", headers={**IDENTITY, "If-None-Match": header})
        assert hit.status_code == 304, header
    other = client.get(f"/api/runs/{run_id}/trace", headers={"If-None-Match": '"nope"'})
    assert other.status_code == 200 and other.json() == first.json()
    # The gzip body has its own tag, and a 304 answers with the tag the client named.
    zipped = client.get(f"/api/runs/{run_id}/trace", headers=GZIP)
    assert zipped.headers["etag"] == gzip_etag(tag)
    named = client.get(
        f"/api/runs/{run_id}/trace", headers={**GZIP, "If-None-Match": zipped.headers["etag"]}
    )
    assert named.status_code == 304 and named.headers["etag"] == zipped.headers["etag"]
    assert "accept-encoding" in named.headers["vary"].lower()


def test_every_kind_of_a_finished_runs_data_revalidates(
    client: TestClient, engine: Engine, data_dir: Path
) -> None:
    run_id = trained_run(engine, data_dir)
    artifact = client.get(f"/api/runs/{run_id}/artifacts").json()[0]["url"]
    tags = set()
    for path in [*run_data_paths(run_id), artifact]:
        first = client.get(path)
        assert first.status_code == 200, path
        tag = first.headers["etag"]
        tags.add(tag.removesuffix('-gzip"').removesuffix('"'))
        again = client.get(path, headers={"If-None-Match": tag})
        assert again.status_code == 304, path
    assert len(tags) == 1  # one version of the run: the URL tells its parts apart
    # A query's own validation comes first.
    bad = client.get(f"/api/runs/{run_id}/trace?max_points=1", headers={"If-None-Match": "*"})
    assert bad.status_code == 422
    missing = client.get("/api/runs/999/trace", headers={"If-None-Match": "*"})
    assert missing.status_code == 404


def test_a_running_run_is_never_answered_304(client: TestClient, engine: Engine) -> None:
    run_id = queue.enqueue(engine, config_dict())
    lease = claim_run(engine, run_id)
    queue.write_batch(
        engine,
        lease,
        queue.MetricBatch(
            episodes=[EPISODE], evaluations=[], traces=[(0, sample_trace(50))], progress=0.1
        ),
        lease_s=60,
    )
    for path in run_data_paths(run_id):
        response = client.get(path, headers={"If-None-Match": "*"})
        assert response.status_code == 200, path
        assert "etag" not in response.headers, path
        assert response.headers["cache-control"] == "no-cache", path
    # New rows show at once, whatever the client sent.
    before = client.get(f"/api/runs/{run_id}/episodes").json()["items"]
    queue.write_batch(
        engine, lease, queue.MetricBatch(episodes=[{**EPISODE, "episode": 1}]), lease_s=60
    )
    after = client.get(f"/api/runs/{run_id}/episodes", headers={"If-None-Match": "*"}).json()
    assert len(after["items"]) == len(before) + 1
    # Finished: now it has a tag.
    queue.complete(engine, lease, {"return": -1.0, "cost": 1.0})
    assert client.get(f"/api/runs/{run_id}/episodes").headers["etag"]


def test_the_tag_changes_when_the_run_is_retried(client: TestClient, engine: Engine) -> None:
    run_id = queue.enqueue(engine, config_dict())
    queue.fail(engine, claim_run(engine, run_id), "boom")
    failed = client.get(f"/api/runs/{run_id}", headers=IDENTITY)
    tag = failed.headers["etag"]
    assert failed.json()["status"] == "failed"
    assert client.post(f"/api/runs/{run_id}/retry").status_code == 200
    queued = client.get(f"/api/runs/{run_id}", headers={"If-None-Match": tag})
    assert queued.status_code == 200 and queued.json()["status"] == "queued"
    assert "etag" not in queued.headers
    queue.fail(engine, claim_run(engine, run_id), "boom again")
    failed_again = client.get(f"/api/runs/{run_id}", headers={**IDENTITY, "If-None-Match": tag})
    assert failed_again.status_code == 200 and failed_again.json()["attempt"] == 2
    assert failed_again.headers["etag"] not in (tag, None)


def test_a_reused_run_id_gets_another_tag(client: TestClient, engine: Engine) -> None:
    first = store_finished_run(engine, seed=1)
    tag = client.get(f"/api/runs/{first}/trace", headers=IDENTITY).headers["etag"]
    assert client.delete(f"/api/runs/{first}").status_code == 204
    second = store_finished_run(engine, seed=2)
    assert second == first  # SQLite hands the id out again
    again = client.get(f"/api/runs/{second}/trace", headers={**IDENTITY, "If-None-Match": tag})
    assert again.status_code == 200 and again.headers["etag"] != tag


# --- the trace of a run not evaluated yet ----------------------------------------------------


def test_no_trace_yet_is_204_while_the_run_is_live(client: TestClient, engine: Engine) -> None:
    run_id = queue.enqueue(engine, config_dict())
    queued = client.get(f"/api/runs/{run_id}/trace?episode=last")
    assert queued.status_code == 204 and queued.content == b""
    assert queued.headers["cache-control"] == "no-cache" and "etag" not in queued.headers
    lease = claim_run(engine, run_id)
    queue.write_batch(engine, lease, queue.MetricBatch(episodes=[EPISODE]), lease_s=60)
    assert client.get(f"/api/runs/{run_id}/trace").status_code == 204  # "last" by default
    assert client.get(f"/api/runs/{run_id}/trace?episode=3").status_code == 404  # that one: no
    queue.write_batch(engine, lease, queue.MetricBatch(traces=[(0, sample_trace(20))]), lease_s=60)
    assert client.get(f"/api/runs/{run_id}/trace?fields=t").json()["original_points"] == 20
    missing_field = client.get(f"/api/runs/{run_id}/trace?fields=altitude")
    assert missing_field.status_code == 404
    # Finished without a trace: there will never be one, so that stays a 404.
    never = store_finished_run(engine, trace_steps=0)
    assert client.get(f"/api/runs/{never}/trace").status_code == 404


def test_the_openapi_document_declares_304_and_204(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for path in (
        "/api/runs/{run_id}",
        "/api/runs/{run_id}/episodes",
        "/api/runs/{run_id}/trace",
        "/api/runs/{run_id}/log",
        "/api/runs/{run_id}/artifacts",
        "/api/runs/{run_id}/artifacts/{artifact_id}",
    ):
        assert "304" in paths[path]["get"]["responses"], path
    assert "204" in paths["/api/runs/{run_id}/trace"]["get"]["responses"]
    assert "304" not in paths["/api/runs"]["get"]["responses"]  # the list changes all the time


# --- helpers -------------------------------------------------------------------------------


def test_etag_matching_and_accept_encoding() -> None:
    assert etag_matches('"a"', '"a"') and etag_matches('W/"a"', '"a"')
    assert etag_matches('"b", "a"', '"a"') and etag_matches("*", '"a"')
    assert not etag_matches(None, '"a"') and not etag_matches('"ab"', '"a"')
    assert accepts_gzip("gzip, deflate, br") and accepts_gzip("*")
    assert accepts_gzip("br;q=1.0, gzip;q=0.5")
    assert not accepts_gzip("gzip;q=0") and not accepts_gzip("identity") and not accepts_gzip(None)
    assert not accepts_gzip("*;q=0") and not accepts_gzip("gzip;q=0, *")
    assert gzip_etag('"a"') == '"a-gzip"' and gzip_etag('W/"a"') == 'W/"a"'

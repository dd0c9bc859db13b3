"""Gzip compression of responses, and ETags that tell the gzip and identity bodies apart.

``Compression`` wraps Starlette's ``GZipMiddleware``: a response of at least
``GZIP_MINIMUM_BYTES`` is gzip-encoded when the request accepts gzip, with
``Vary: Accept-Encoding``. That covers the dashboard's files, JSON and CSV; a streaming response
(the CSV exports) stays streaming (each chunk is compressed and flushed as it is sent). Never
compressed: server-sent events (``text/event-stream``: a buffered stream would never arrive),
files that are compressed already (checkpoints are zip archives sent as
``application/octet-stream``; images), partial (206) responses and responses that already have a
``Content-Encoding`` (plotly.min.js, gzipped once by ``backend.static_files``).

A strong ETag names one representation, and the gzip body is another one than the identity body
(RFC 9110 8.8.1). So a strong ETag on a gzip response gets the suffix ``-gzip`` inside its
quotes; ``If-None-Match`` tags with that suffix are passed to the app without it (which then
compares with the tags it knows, as StaticFiles and ``backend.caching`` do); and a 304 answering
a suffixed tag gets the suffix back. ``If-Range`` is left alone: a range is a slice of the
identity body, so a gzip tag must not match it. Brotli is not used: no brotli package is
installed (gzip keeps the server free of compiled extras).
"""

from __future__ import annotations

from starlette.datastructures import Headers, MutableHeaders
from starlette.middleware.gzip import DEFAULT_EXCLUDED_CONTENT_TYPES, GZipMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

GZIP_MINIMUM_BYTES = 1024  # below about a TCP packet, gzip saves no round trip
# Level 1 per response: a 2,000-point trace (250 KB of JSON) gzips to 114 KB in 2 ms; level 6
# saves another 8 % for 9x the CPU (20 ms), more than those bytes take on a 10 Mbit/s link.
GZIP_LEVEL = 1
GZIP_ETAG_SUFFIX = "-gzip"
NEVER_COMPRESSED: tuple[str, ...] = (
    *DEFAULT_EXCLUDED_CONTENT_TYPES,
    "text/event-stream",  # in Starlette's defaults too; the stream must never be buffered
    "application/octet-stream",  # checkpoint downloads (zip archives)
)


def accepts_gzip(accept_encoding: str | None) -> bool:
    """Whether an ``Accept-Encoding`` value allows gzip (``gzip``/``*`` without ``q=0``)."""
    weights: dict[str, float] = {}
    for item in (accept_encoding or "").split(","):
        coding, _, params = item.strip().partition(";")
        weight = 1.0
        for param in params.split(";"):
            name, _, value = param.strip().partition("=")
            if name.strip().lower() == "q":
                try:
                    weight = float(value)
                except ValueError:
                    weight = 0.0
        if coding.strip():
            weights[coding.strip().lower()] = weight
    return weights.get("gzip", weights.get("*", 0.0)) > 0


def gzip_etag(etag: str) -> str:
    """The tag of the gzip body of the representation tagged ``etag`` (weak tags unchanged)."""
    if etag.startswith("W/") or not etag.endswith('"') or len(etag) < 2:
        return etag
    return f'{etag[:-1]}{GZIP_ETAG_SUFFIX}"'


def _identity_tags(if_none_match: str) -> tuple[str, dict[str, str]]:
    """``If-None-Match`` with each gzip tag replaced by its identity tag, and identity tag ->
    gzip tag for those named only in their gzip form (what a 304 answers with)."""
    suffix = f'{GZIP_ETAG_SUFFIX}"'
    tags = [tag.strip() for tag in if_none_match.split(",") if tag.strip()]
    named = {tag.removeprefix("W/") for tag in tags}
    rewritten: list[str] = []
    restored: dict[str, str] = {}
    for tag in tags:
        if tag.endswith(suffix):
            gzip_tag = tag.removeprefix("W/")
            tag = f'{tag[: -len(suffix)]}"'
            identity = tag.removeprefix("W/")
            if identity not in named:
                restored[identity] = gzip_tag
        rewritten.append(tag)
    return ", ".join(rewritten), restored


class Compression:
    """ASGI middleware: gzip (``GZipMiddleware``) plus the gzip ETags described above."""

    def __init__(
        self,
        app: ASGIApp,
        minimum_size: int = GZIP_MINIMUM_BYTES,
        compresslevel: int = GZIP_LEVEL,
    ) -> None:
        self.app = app
        self.gzip = GZipMiddleware(
            app,
            minimum_size=minimum_size,
            compresslevel=compresslevel,
            exclude_content_types=NEVER_COMPRESSED,
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        restored: dict[str, str] = {}
        if_none_match = Headers(scope=scope).get("if-none-match")
        if if_none_match and GZIP_ETAG_SUFFIX in if_none_match:
            rewritten, restored = _identity_tags(if_none_match)
            scope = dict(scope)
            scope["headers"] = [
                (name, rewritten.encode("latin-1") if name == b"if-none-match" else value)
                for name, value in scope["headers"]
            ]

        async def send_with_tags(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(raw=message.setdefault("headers", []))
                etag = headers.get("etag")
                if message["status"] == 304:
                    vary = {token.strip().lower() for token in headers.get("vary", "").split(",")}
                    if "accept-encoding" not in vary:  # what the full answer would say
                        headers.add_vary_header("Accept-Encoding")
                    if etag is not None and etag in restored:
                        headers["etag"] = restored[etag]
                elif etag is not None and headers.get("content-encoding") == "gzip":
                    headers["etag"] = gzip_etag(etag)
            await send(message)

        await self.gzip(scope, receive, send_with_tags)

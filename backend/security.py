"""Who may talk to the server: the bearer token of mutating endpoints, and the Host/Origin check.

The token is checked only when ``EMPC_API_TOKEN`` is set. The Host check runs on every request:
without it a page on any domain could re-point that domain at 127.0.0.1 (DNS rebinding) and
drive the local API with same-origin requests, which CORS never sees. Writes that a browser sends
from another origin (cross-site form posts) are refused by the Origin check.
"""

from __future__ import annotations

import hmac
import json
from collections.abc import Iterable
from urllib.parse import urlsplit

from fastapi import HTTPException, Request
from starlette.types import ASGIApp, Receive, Scope, Send

BEARER_PREFIX = "bearer "
# Always served: the names of this machine's loopback interface.
LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "[::1]")
ANY_HOST = "*"
WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
HOST_REFUSED = (
    "The Host header is not a name this server answers (localhost, 127.0.0.1, [::1], the --host "
    "it serves on, or one in EMPC_ALLOWED_HOSTS)."
)
ORIGIN_REFUSED = (
    "A write from a page of another origin (its Origin header is not an allowed host of "
    "EMPC_ALLOWED_HOSTS, nor an origin of EMPC_CORS_ORIGINS)."
)
_SHOWN_CHARS = 100  # of a refused header, in the error message


def token_matches(presented: str, expected: str) -> bool:
    """Constant-time comparison (bytes, so that non-ASCII input cannot raise)."""
    return hmac.compare_digest(presented.encode("utf-8"), expected.encode("utf-8"))


def check_bearer_token(request: Request, expected: str | None) -> None:
    """Raise 401 unless the request carries ``Authorization: Bearer <expected>``."""
    if not expected:
        return
    header = request.headers.get("authorization", "")
    presented = (
        header[len(BEARER_PREFIX) :].strip() if header.lower().startswith(BEARER_PREFIX) else ""
    )
    if not presented or not token_matches(presented, expected):
        raise HTTPException(
            status_code=401,
            detail="missing or wrong API token (send Authorization: Bearer <token>)",
            headers={"WWW-Authenticate": "Bearer"},
        )


def normalize_host(name: str) -> str:
    """A host name as the check compares it: lower case, IPv6 literals in brackets, no port."""
    name = name.strip().lower()
    if name.startswith("["):
        return name[: name.find("]") + 1] if "]" in name else name
    if name.count(":") > 1:  # an IPv6 literal as --host takes it ("::1")
        return f"[{name}]"
    return name.split(":", 1)[0]


def allowed_host_names(configured: Iterable[str], bind_host: str | None) -> frozenset[str]:
    """The loopback names, the interface the server binds and ``EMPC_ALLOWED_HOSTS``."""
    names = [*LOOPBACK_HOSTS, *([bind_host] if bind_host else []), *configured]
    return frozenset(normalize_host(name) for name in names)


class HostOriginCheck:
    """ASGI middleware: 400 for a Host not in ``allowed_hosts``; 403 for a foreign ``Origin``
    on a write.

    An ``Origin`` is allowed when it is the request's own origin (same host and port), one of
    ``cors_origins``, or on an allowed host (any scheme and port: a proxy in front may change
    them). Requests without ``Origin`` (curl, the Python client) are not checked for it. Every
    HTTP request passes through here, static files and event streams included.
    """

    def __init__(
        self, app: ASGIApp, allowed_hosts: frozenset[str], cors_origins: Iterable[str]
    ) -> None:
        self.app = app
        self.any_host = ANY_HOST in allowed_hosts
        self.allowed_hosts = allowed_hosts - {ANY_HOST}
        self.cors_origins = frozenset(origin.rstrip("/").lower() for origin in cors_origins)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {key: value for key, value in scope["headers"] if key in (b"host", b"origin")}
        host = headers.get(b"host", b"").decode("latin-1")
        if not self.any_host and normalize_host(host) not in self.allowed_hosts:
            await _refuse(send, 400, f"{HOST_REFUSED} Host: {host[:_SHOWN_CHARS]!r}")
            return
        origin = headers.get(b"origin")
        if origin is not None and scope["method"] in WRITE_METHODS:
            text = origin.decode("latin-1")
            if not self._origin_allowed(text, host):
                await _refuse(send, 403, f"{ORIGIN_REFUSED} Origin: {text[:_SHOWN_CHARS]!r}")
                return
        await self.app(scope, receive, send)

    def _origin_allowed(self, origin: str, host: str) -> bool:
        origin = origin.strip().rstrip("/").lower()
        if origin in self.cors_origins:
            return True
        netloc = urlsplit(origin).netloc
        if not netloc:  # "null" (sandboxed frames, file: pages) or garbage
            return False
        return netloc == host.strip().lower() or normalize_host(netloc) in self.allowed_hosts


async def _refuse(send: Send, status: int, message: str) -> None:
    body = json.dumps({"detail": message}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})

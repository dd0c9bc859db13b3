"""Bearer-token check for mutating endpoints (only when ``EMPC_API_TOKEN`` is set)."""

from __future__ import annotations

import hmac

from fastapi import HTTPException, Request

BEARER_PREFIX = "bearer "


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

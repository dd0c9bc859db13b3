"""Server-sent events: wire format and a polling stream that never holds a DB session open."""

from __future__ import annotations

import json
from typing import Any

from backend.json_safety import finite_or_none


def format_event(event: str, data: Any, event_id: int | None = None) -> str:
    """One SSE message; ``data`` is sent as one line of JSON (non-finite numbers as null)."""
    lines = [f"event: {event}"]
    if event_id is not None:
        lines.append(f"id: {event_id}")
    payload = json.dumps(finite_or_none(data), separators=(",", ":"), allow_nan=False, default=str)
    lines.append(f"data: {payload}")
    return "\n".join(lines) + "\n\n"


def format_comment(text: str) -> str:
    """A comment line: ignored by EventSource, keeps proxies from closing an idle stream."""
    return f": {text}\n\n"

"""The server's settings: the shared ``db.settings.Settings`` plus what only the API needs.

One object per process: ``get_server_settings()`` is what the app and ``empc serve`` read; it *is*
a ``db.settings.Settings`` (a subclass), so the storage layer takes the same object.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, field_validator
from pydantic_settings import NoDecode

from db.settings import Settings

# The repo's frontend/ folder, next to the backend package.
DEFAULT_FRONTEND_DIR = Path(__file__).resolve().parent.parent / "frontend"


class ServerSettings(Settings):
    frontend_dir: Path = Field(
        DEFAULT_FRONTEND_DIR, description="Folder of the dashboard's static files, served at /."
    )
    max_sweep_runs: int = Field(
        500, ge=1, description="Largest grid one POST /api/sweeps or POST /api/reproduce may plan."
    )
    api_busy_timeout_ms: int = Field(
        5000,
        ge=0,
        description="How long an API request waits for SQLite's write lock before answering 503.",
    )
    trace_cache_mb: int = Field(
        256, ge=0, description="Memory for decoded traces kept between requests (0 = none)."
    )
    retry_after_s: int = Field(2, ge=1, description="Retry-After sent with 503 responses.")
    api_bundle_max_bytes: int = Field(
        200 * 2**20,
        ge=1,
        description="Largest bundle POST /api/import takes (413 beyond; the archive and what "
        "it unpacks to).",
    )
    sse_poll_interval_s: float = Field(
        0.5, gt=0.0, description="How often an event stream looks for new rows."
    )
    sse_keepalive_s: float = Field(
        15.0, gt=0.0, description="Comment line interval on event streams."
    )
    # NoDecode: the variable is a comma-separated list, not JSON.
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="Host names the server answers besides localhost, 127.0.0.1, [::1] and the "
        "--host it serves on (comma-separated: a proxy's or a LAN name; * answers any); "
        "another Host header gets 400, a write from a page on another host 403.",
    )

    @field_validator("allowed_hosts", mode="before")
    @classmethod
    def _split_host_names(cls, value: Any) -> Any:
        names = value.split(",") if isinstance(value, str) else value
        if not isinstance(names, list):
            return names
        names = [name.strip() if isinstance(name, str) else name for name in names]
        names = [name for name in names if name != ""]
        for name in names:
            if isinstance(name, str) and ("/" in name or " " in name):
                raise ValueError(f"{name!r} is not a host name (no scheme, path or spaces)")
        return names


@lru_cache(maxsize=1)
def get_server_settings() -> ServerSettings:
    return ServerSettings()

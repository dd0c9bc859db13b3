"""The one settings object, read from ``EMPC_*`` environment variables.

Lives in ``db`` because every process (server, worker, CLI) needs the storage settings and ``db``
is the lowest layer that all of them may import.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EMPC_", extra="ignore")

    data_dir: Path = Field(Path("./data"), description="Where the SQLite file and artifacts live.")
    database_url: str | None = Field(
        None, description="SQLAlchemy URL; default sqlite:///<data_dir>/empc.sqlite3."
    )
    api_token: str | None = Field(None, description="Bearer token required by mutating endpoints.")
    cors_origins: list[str] = Field(default_factory=list, description="Allowed CORS origins.")
    max_body_bytes: int = Field(1 << 20, description="Larger request bodies get 413.")

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'empc.sqlite3').resolve()}"

    @property
    def artifacts_dir(self) -> Path:
        return self.data_dir / "artifacts"


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return Settings()

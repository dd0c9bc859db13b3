"""The one settings object, read from ``EMPC_*`` environment variables.

Lives in ``db`` because every process (server, worker, CLI) needs the storage settings and ``db``
is the lowest layer that all of them may import.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

# The repo's committed export (docs/results/, next to the db package): the published results.
REPO_PUBLISHED_RESULTS_DIR = Path(__file__).resolve().parent.parent / "docs" / "results"


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="EMPC_", extra="ignore")

    data_dir: Path = Field(Path("./data"), description="Where the SQLite file and artifacts live.")
    published_results_dir: Path | None = Field(
        default_factory=lambda: (
            REPO_PUBLISHED_RESULTS_DIR if REPO_PUBLISHED_RESULTS_DIR.is_dir() else None
        ),
        description="The published results' export (runs.csv, evaluation_episodes.csv, "
        "run_configs.json) that `empc restore-published` and POST /api/published-results "
        "restore; default: the repo's docs/results when the package runs from the repo.",
    )
    database_url: str | None = Field(
        None, description="SQLAlchemy URL; default sqlite:///<data_dir>/empc.sqlite3."
    )
    api_token: str | None = Field(None, description="Bearer token required by mutating endpoints.")
    cors_origins: list[str] = Field(default_factory=list, description="Allowed CORS origins.")
    max_body_bytes: int = Field(1 << 20, description="Larger request bodies get 413.")
    bundle_max_bytes: int = Field(
        2 * 2**30,
        ge=1,
        description="Largest bundle `empc import` takes (the archive and what it unpacks to).",
    )

    # Workers (``empc worker``); the lease must outlast several heartbeats.
    worker_lease_s: float = Field(
        60.0,
        gt=0.0,
        le=86_400.0,
        description="A claimed run is requeued this long after its last heartbeat.",
    )
    worker_heartbeat_interval_s: float = Field(
        10.0, gt=0.0, le=3600.0, description="Workers extend leases (and see cancels) this often."
    )
    worker_flush_interval_s: float = Field(
        1.0, gt=0.0, le=3600.0, description="Reported metrics reach the database within this delay."
    )
    worker_poll_interval_s: float = Field(
        1.0, gt=0.0, le=3600.0, description="An idle worker looks for queued runs this often."
    )
    worker_sweep_interval_s: float = Field(
        15.0, gt=0.0, le=3600.0, description="Workers requeue runs with expired leases this often."
    )
    worker_shutdown_grace_s: float = Field(
        20.0, ge=0.0, le=3600.0, description="On SIGTERM, running runs may finish for this long."
    )
    worker_cancel_grace_s: float = Field(
        10.0, ge=0.0, le=3600.0, description="A cancelled run that does not stop in time is killed."
    )
    worker_run_time_limit_s: float | None = Field(
        None,
        gt=0.0,
        description="Fail a run that has run this long (s) unless its config sets "
        "max_wall_time_s; a run that hangs but whose worker still heartbeats would else hold "
        "its slot forever. None: no limit.",
    )
    worker_run_nice: int = Field(
        10,
        ge=0,
        le=19,
        description="Run processes run at this niceness (or the worker's own, if higher): a lower "
        "CPU priority than the API's, so that the dashboard stays responsive while workers train. "
        "0: the worker's own.",
    )
    worker_preload_modules: list[str] = Field(
        default_factory=lambda: [
            "worker.runner.training",
            "worker.empc.evaluation",
            "worker.empc.triggers",
            "worker.agents.learning",
        ],
        description="Imported once by the fork server so that each run starts without import cost.",
    )

    @model_validator(mode="after")
    def _heartbeat_within_lease(self) -> Settings:
        if self.worker_heartbeat_interval_s >= self.worker_lease_s:
            raise ValueError(
                "EMPC_WORKER_HEARTBEAT_INTERVAL_S: must be shorter than EMPC_WORKER_LEASE_S"
            )
        return self

    @field_validator("api_token", "database_url", "published_results_dir", mode="before")
    @classmethod
    def _empty_is_unset(cls, value: object) -> object:
        # docker-compose passes unset variables as empty strings.
        return None if value == "" else value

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

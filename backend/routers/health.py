"""``/healthz``: the server is up and its database answers."""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from fastapi import APIRouter
from sqlalchemy import text

from backend.dependencies import EngineDep, SettingsDep
from backend.schemas import HealthOut
from db.engine import read_session

router = APIRouter(tags=["health"])


def _package_version() -> str:
    try:
        return version("empc-dashboard")
    except PackageNotFoundError:
        return "unknown"


@router.get("/healthz", response_model=HealthOut)
def healthz(engine: EngineDep, settings: SettingsDep) -> HealthOut:
    with read_session(engine) as session:
        session.execute(text("SELECT 1 FROM runs LIMIT 1"))  # also proves the schema exists
    return HealthOut(
        status="ok",
        database="ok",
        auth_required=bool(settings.api_token),
        version=_package_version(),
    )

"""The dashboard at ``/`` and plotly.js (from the installed plotly package) at ``/vendor``."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from fastapi import FastAPI, HTTPException
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

PLOTLY_BUNDLE = Path("package_data") / "plotly.min.js"
VENDOR_CACHE_CONTROL = "public, max-age=86400"


def plotly_bundle_path() -> Path | None:
    """plotly.min.js inside the installed plotly package, found without importing plotly."""
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / PLOTLY_BUNDLE
    return path if path.is_file() else None


def mount_static(app: FastAPI, frontend_dir: Path) -> None:
    """Register ``/vendor/plotly.min.js`` and mount the frontend last (it catches ``/``)."""
    bundle = plotly_bundle_path()

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def plotly_js() -> FileResponse:
        if bundle is None:
            raise HTTPException(404, "plotly is not installed")
        return FileResponse(
            bundle, media_type="text/javascript", headers={"Cache-Control": VENDOR_CACHE_CONTROL}
        )

    if not frontend_dir.is_dir():
        message = f"dashboard files not found in {frontend_dir} (set EMPC_FRONTEND_DIR)"

        @app.get("/", include_in_schema=False)
        def no_frontend() -> None:
            raise HTTPException(404, message)

        return
    app.mount("/", StaticFiles(directory=frontend_dir, html=True), name="frontend")

"""The dashboard at ``/`` and plotly.js (from the installed plotly package) at ``/vendor``.

plotly.min.js (4.8 MB) is gzipped once, at its first request, and kept in memory: gzipping it
per request would cost a fifth of a second of CPU each time. It may be cached for a day
(``VENDOR_CACHE_CONTROL``) and then revalidates with its ETag. The dashboard's own files are
``Cache-Control: no-cache``: a browser keeps them but revalidates each load (304 when unchanged),
so after an upgrade it never mixes old and new modules. Both get gzip ETags from
``backend.compression``.
"""

from __future__ import annotations

import gzip
import hashlib
import importlib.util
import os
import threading
from pathlib import Path

from fastapi import FastAPI, HTTPException, Request
from fastapi.responses import FileResponse, Response
from fastapi.staticfiles import StaticFiles
from starlette.types import Scope

from backend.caching import etag_matches
from backend.compression import accepts_gzip

PLOTLY_BUNDLE = Path("package_data") / "plotly.min.js"
VENDOR_CACHE_CONTROL = "public, max-age=86400"
FRONTEND_CACHE_CONTROL = "no-cache"
BUNDLE_GZIP_LEVEL = 9  # once per process: the smallest body is worth the 0.3 s


def plotly_bundle_path() -> Path | None:
    """plotly.min.js inside the installed plotly package, found without importing plotly."""
    spec = importlib.util.find_spec("plotly")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / PLOTLY_BUNDLE
    return path if path.is_file() else None


class PrecompressedFile:
    """A file that does not change while the server runs, and its gzip body, made once."""

    def __init__(self, path: Path) -> None:
        self.path = path
        stat = path.stat()
        stamp = f"{stat.st_mtime}-{stat.st_size}".encode()
        self.etag = f'"{hashlib.md5(stamp, usedforsecurity=False).hexdigest()}"'
        self._gzip: bytes | None = None
        self._lock = threading.Lock()

    def gzipped(self) -> bytes:
        with self._lock:  # concurrent first requests compress it once
            if self._gzip is None:
                self._gzip = gzip.compress(self.path.read_bytes(), BUNDLE_GZIP_LEVEL, mtime=0)
            return self._gzip


class FrontendFiles(StaticFiles):
    """StaticFiles whose answers (304s included) say ``Cache-Control: no-cache``."""

    def file_response(
        self,
        full_path: str | os.PathLike[str],
        stat_result: os.stat_result,
        scope: Scope,
        status_code: int = 200,
    ) -> Response:
        response = super().file_response(full_path, stat_result, scope, status_code)
        response.headers["Cache-Control"] = FRONTEND_CACHE_CONTROL
        return response


def mount_static(app: FastAPI, frontend_dir: Path) -> None:
    """Register ``/vendor/plotly.min.js`` and mount the frontend last (it catches ``/``)."""
    path = plotly_bundle_path()
    bundle = PrecompressedFile(path) if path is not None else None

    @app.get("/vendor/plotly.min.js", include_in_schema=False)
    def plotly_js(request: Request) -> Response:
        if bundle is None:
            raise HTTPException(404, "plotly is not installed")
        headers = {
            "Cache-Control": VENDOR_CACHE_CONTROL,
            "ETag": bundle.etag,
            "Vary": "Accept-Encoding",
        }
        if etag_matches(request.headers.get("if-none-match"), bundle.etag):
            return Response(status_code=304, headers=headers)
        if accepts_gzip(request.headers.get("accept-encoding")) and "range" not in request.headers:
            return Response(
                bundle.gzipped(),
                media_type="text/javascript",
                headers={**headers, "Content-Encoding": "gzip"},
            )
        return FileResponse(bundle.path, media_type="text/javascript", headers=headers)

    if not frontend_dir.is_dir():
        message = f"dashboard files not found in {frontend_dir} (set EMPC_FRONTEND_DIR)"

        @app.get("/", include_in_schema=False)
        def no_frontend() -> None:
            raise HTTPException(404, message)

        return
    app.mount("/", FrontendFiles(directory=frontend_dir, html=True), name="frontend")

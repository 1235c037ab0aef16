"""The browser frontend (``frontend/``: static pages and ES modules), served at ``/`` as the
router's fallback: whatever no route takes (also routes included later), it answers.

- ``/vendor/uplot/``: uPlot's dist files from ``frontend/node_modules`` (``make install``
  runs ``npm ci``; nothing comes from a CDN);
- any other path that is not a file: ``index.html``, so deep links (``/runs/12``) work;
- anything under ``/api/`` that no API route took: a JSON 404 in the API's error format.
"""

from __future__ import annotations

import logging
from pathlib import Path

from fastapi import FastAPI
from starlette.exceptions import HTTPException
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.staticfiles import StaticFiles
from starlette.types import Receive, Scope, Send

log = logging.getLogger("valverig.api.frontend")

FRONTEND_DIR = Path(__file__).resolve().parents[3] / "frontend"
NO_CACHE = {"Cache-Control": "no-cache"}
UPLOT_PREFIX = "/vendor/uplot"


class SPAStaticFiles(StaticFiles):
    """Static files with ``index.html`` for unknown paths that look like pages."""

    async def get_response(self, path: str, scope: Scope) -> Response:
        try:
            resp = await super().get_response(path, scope)
        except HTTPException as err:
            if err.status_code != 404 or "." in path.rsplit("/", 1)[-1]:
                raise
            resp = FileResponse(Path(str(self.directory)) / "index.html")
        resp.headers.update(NO_CACHE)
        return resp


class FrontendApp:
    """The fallback ASGI app: a JSON 404 under /api, uPlot under /vendor/uplot, else the
    frontend's files (index.html for page paths)."""

    def __init__(self, directory: Path) -> None:
        self.pages = SPAStaticFiles(directory=directory, html=True)
        uplot = directory / "node_modules" / "uplot" / "dist"
        self.uplot = StaticFiles(directory=uplot) if uplot.is_dir() else None
        if self.uplot is None:
            log.warning("uPlot is not installed (%s): run `make install`", uplot)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "")
        if scope["type"] != "http" or path == "/api" or path.startswith("/api/"):
            resp: Response = JSONResponse(status_code=404, content={"detail": [{
                "loc": ["path"], "msg": f"no API operation at {path}; see /docs",
                "type": "not_found"}]})
            await resp(scope, receive, send)
            return
        if self.uplot is not None and path.startswith(UPLOT_PREFIX + "/"):
            root = scope.get("root_path", "")
            # ASGI paths include the root path: strip it and the prefix for the files
            await self.uplot({**scope, "root_path": root + UPLOT_PREFIX}, receive, send)
            return
        await self.pages(scope, receive, send)


def mount_frontend(app: FastAPI, directory: Path = FRONTEND_DIR) -> None:
    """Serve the frontend for every path no route takes."""
    if not (directory / "index.html").is_file():
        log.warning("no frontend at %s: serving the API only", directory)
        return
    app.router.default = FrontendApp(directory)

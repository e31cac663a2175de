"""`/docs` (Swagger UI) and `/redoc`, served with their scripts and styles from this server.

FastAPI's own pages load Swagger UI and ReDoc from a CDN, which a machine without internet
access (a hospital network, a lab's closed subnet) cannot reach. The `fastapi-offline` package
ships the same bundles; they are served under `/docs/static`. Each page carries a
Content-Security-Policy that allows these files and its own inline start-up script only.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

from .security import docs_policy

STATIC_PATH = "/docs/static"
# The package's data folder: swagger-ui-bundle.js, swagger-ui.css, redoc.standalone.js, favicon.png.
_BUNDLES = Path(str(files("fastapi_offline") / "static"))


def install_docs(app: FastAPI) -> None:
    """Serve the documentation pages of `app` (created with `docs_url=None, redoc_url=None`)."""
    app.mount(STATIC_PATH, StaticFiles(directory=_BUNDLES), name="docs-static")

    @app.get("/docs", include_in_schema=False)
    async def swagger_ui(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        page = get_swagger_ui_html(
            openapi_url=f"{root}{app.openapi_url}",
            title=f"{app.title} - Swagger UI",
            swagger_js_url=f"{root}{STATIC_PATH}/swagger-ui-bundle.js",
            swagger_css_url=f"{root}{STATIC_PATH}/swagger-ui.css",
            swagger_favicon_url=f"{root}{STATIC_PATH}/favicon.png",
            # No call to the public validator service (validator.swagger.io).
            swagger_ui_parameters={"validatorUrl": None},
        )
        return _with_policy(page)

    @app.get("/redoc", include_in_schema=False)
    async def redoc(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        page = get_redoc_html(
            openapi_url=f"{root}{app.openapi_url}",
            title=f"{app.title} - ReDoc",
            redoc_js_url=f"{root}{STATIC_PATH}/redoc.standalone.js",
            redoc_favicon_url=f"{root}{STATIC_PATH}/favicon.png",
            with_google_fonts=False,
        )
        return _with_policy(page)


def _with_policy(page: HTMLResponse) -> HTMLResponse:
    page.headers["Content-Security-Policy"] = docs_policy(bytes(page.body).decode())
    return page

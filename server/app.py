"""The FastAPI application: `create_app(settings)` wires the runtime, the routers and the error handlers."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from .config import Settings
from .errors import Problem, install_handlers
from .health.endpoints import router as health_router
from .runtime import Runtime
from .surgeries.endpoints import router as surgeries_router

API_DESCRIPTION = """\
Self-supervised surgical tool segmentation as a service: upload a surgery's video and joint
log, run calibration, training and segmentation, fetch masks as pre-annotations.

Every route but `/healthz` and `/readyz` needs `Authorization: Bearer <token>` (made with
`ssts token create --org NAME`). Every error is RFC 9457 `application/problem+json`.
Frames are numbered from 0.
"""


def create_app(settings: Settings | None = None) -> FastAPI:
    """The API for `settings` (from the environment when None). Migrations run on start-up."""
    settings = settings or Settings()
    runtime = Runtime.from_settings(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        if settings.migrate_on_startup:
            await run_in_threadpool(runtime.migrate)
        # The jobs slice starts the in-process worker here (and stops it below).
        try:
            yield
        finally:
            runtime.close()

    app = FastAPI(
        title="SSTS",
        version="0.1.0",
        description=API_DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.runtime = runtime
    install_handlers(app)
    app.include_router(health_router)
    app.include_router(surgeries_router)
    _register_problem_schema(app)
    return app


def _register_problem_schema(app: FastAPI) -> None:
    """Make `Problem` a named component, which the routes' problem+json responses refer to."""
    original = app.openapi

    def openapi() -> dict[str, object]:
        if app.openapi_schema is None:
            schema = original()
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            components.setdefault("Problem", Problem.model_json_schema())
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

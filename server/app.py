"""The FastAPI application: `create_app(settings)` wires the runtime, the routers and the error handlers."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio.to_thread
from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from starlette.concurrency import run_in_threadpool

from .calibrations.endpoints import router as calibrations_router
from .config import Settings
from .errors import Problem, install_handlers
from .exports.endpoints import router as exports_router
from .exports.lane import ExportLane
from .health.endpoints import router as health_router
from .jobs.endpoints import router as jobs_router
from .labelstudio.endpoints import router as labelstudio_router
from .limits import ConcurrencyLimit, RequestSlots
from .runtime import Runtime
from .segmentations.endpoints import router as segmentations_router
from .surgeries.endpoints import router as surgeries_router
from .trained_models.endpoints import router as models_router

API_DESCRIPTION = """\
Self-supervised surgical tool segmentation as a service: upload a surgery's video and joint
log, run calibration, training and segmentation, fetch masks as pre-annotations.

Every route but `/healthz` and `/readyz` needs `Authorization: Bearer <token>` (made with
`ssts token create --org NAME`), except that frame and mask URLs may be signed links
(`?expires=...&signature=...`) and the Label Studio ML backend (`/labelstudio`) takes the token
as HTTP Basic password. Every error is RFC 9457 `application/problem+json`.
Frames are numbered from 0.
"""


def create_app(settings: Settings | None = None) -> FastAPI:
    """The API for `settings` (from the environment when None). Migrations run on start-up; with
    `worker_in_process` (the default) worker threads run jobs inside this process."""
    settings = settings or Settings()
    runtime = Runtime.from_settings(settings)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        # Every request in flight can get a thread at each of its hops (server/limits.py).
        limiter = anyio.to_thread.current_default_thread_limiter()
        limiter.total_tokens = max(limiter.total_tokens, settings.max_concurrent_requests + 8)
        if settings.migrate_on_startup:
            await run_in_threadpool(runtime.migrate)
        worker = None
        if settings.worker_in_process:
            # Imported here: the worker brings the engine (torch), which an API-only process never needs.
            from .jobs.worker import InProcessWorker

            worker = InProcessWorker(runtime, settings.workers)
            worker.start()
        try:
            yield
        finally:
            if worker is not None:
                worker.stop()
            runtime.close()

    app = FastAPI(
        title="SSTS",
        version="0.1.0",
        description=API_DESCRIPTION,
        lifespan=lifespan,
    )
    app.state.runtime = runtime
    install_handlers(app)
    # The lane runs ahead of the limit and takes a slot only while it builds an export.
    slots = RequestSlots(settings.max_concurrent_requests)
    app.add_middleware(ConcurrencyLimit, slots=slots)
    app.add_middleware(ExportLane, slots=slots)
    if settings.cors_origins:
        # Outermost, so that every answer carries it, the export lane's and errors included:
        # labelling tools' editors fetch frames and masks with crossorigin="anonymous".
        app.add_middleware(
            CORSMiddleware,
            allow_origins=settings.cors_origins,
            allow_credentials=False,
            allow_methods=["GET", "HEAD", "POST", "PUT", "PATCH", "DELETE"],
            allow_headers=["*"],
            expose_headers=["Content-Disposition", "Content-Length", "Content-Encoding", "Retry-After"],
            max_age=600,
        )
    app.include_router(health_router)
    app.include_router(surgeries_router)
    app.include_router(jobs_router)
    app.include_router(calibrations_router)
    app.include_router(models_router)
    app.include_router(segmentations_router)
    app.include_router(exports_router)
    app.include_router(labelstudio_router)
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

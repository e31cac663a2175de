"""The FastAPI application: `create_app(settings)` wires the runtime, the routers and the error handlers."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware
from starlette.concurrency import run_in_threadpool

from .api_docs import install_docs
from .auth.failures import AuthFailureLimit, AuthFailures
from .calibrations.endpoints import router as calibrations_router
from .client_text import refuse_unstorable_json
from .config import Settings
from .corrections.endpoints import router as corrections_router
from .corrections.endpoints import uploads_router as corrections_uploads_router
from .errors import Problem, install_handlers
from .exports.endpoints import router as exports_router
from .health.endpoints import HEALTH_PATHS
from .health.endpoints import router as health_router
from .hosts import AllowedHosts
from .jobs.endpoints import router as jobs_router
from .labelstudio.endpoints import router as labelstudio_router
from .limits import RequestBodyLimits, UploadTurns
from .runtime import Runtime
from .security import SecurityHeaders
from .segmentations.endpoints import router as segmentations_router
from .surgeries.endpoints import router as surgeries_router
from .surgeries.endpoints import uploads_router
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
        dependencies=[Depends(refuse_unstorable_json)],
        docs_url=None,
        redoc_url=None,
    )
    app.state.runtime = runtime
    app.state.upload_turns = UploadTurns(settings.max_uploads_per_token)
    install_handlers(app)
    install_docs(app)
    app.add_middleware(AuthFailureLimit, failures=AuthFailures(settings.auth_failures_max,
                                                                 settings.auth_failures_window_s))
    app.add_middleware(RequestBodyLimits, idle_s=settings.body_idle_timeout_s,
                       min_rate=settings.body_min_rate_bytes_s, window_s=settings.body_rate_window_s)
    # Orchestrators probe the health checks by the pod's address: those answer any Host.
    app.add_middleware(AllowedHosts, allowed_hosts=settings.trusted_hosts, exempt_paths=HEALTH_PATHS)
    app.add_middleware(SecurityHeaders)
    if settings.cors_origins:
        # Outermost, so that every answer carries it, errors included:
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
    # Every body is cut at its route's limit as it is read (FastAPI's limit, 413). Set per router, not
    # app-wide: the app-wide limit answers a declared Content-Length over it in plain text, past our
    # middleware, where the routes' limits answer through it (server/limits.py makes it a problem).
    for router in (health_router, surgeries_router, jobs_router, calibrations_router, models_router,
                   segmentations_router, exports_router, corrections_router):
        app.include_router(router, max_body_size=settings.max_body_bytes)
    # Uploads stream into storage and check their own limits as they go (server/streaming.py).
    app.include_router(uploads_router)
    app.include_router(corrections_uploads_router)
    # Label Studio's /predict holds every selected task with its annotations and predictions.
    app.include_router(labelstudio_router, max_body_size=settings.max_labelstudio_body_bytes)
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

"""`/healthz` (the process answers) and `/readyz` (its database, storage and queue answer)."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel
from sqlalchemy import text
from starlette.concurrency import run_in_threadpool

from ..deps import RuntimeDep
from ..errors import problem_responses
from ..routing import CommittingRoute
from ..runtime import Runtime
from .errors import NotReady

router = APIRouter(route_class=CommittingRoute, tags=["health"])

# Orchestrators probe these by the pod's address, without a token (server/app.py).
HEALTH_PATHS = frozenset({"/healthz", "/readyz"})


class Health(BaseModel):
    status: str


class Readiness(BaseModel):
    status: str
    checks: dict[str, str]


@router.get("/healthz", summary="Liveness: the process answers")
async def healthz() -> Health:
    return Health(status="ok")


@router.get("/readyz", summary="Readiness: the database and storage answer", responses=problem_responses(NotReady))
async def readyz(runtime: RuntimeDep) -> Readiness:
    checks = await run_in_threadpool(_run_checks, runtime)
    failed = {name: result for name, result in checks.items() if result != "ok"}
    if failed:
        raise NotReady("; ".join(f"{name}: {result}" for name, result in failed.items()), checks=checks)
    return Readiness(status="ok", checks=checks)


def check_database(runtime: Runtime) -> None:
    with runtime.engine.connect() as connection:
        connection.execute(text("SELECT 1"))


def _run_checks(runtime: Runtime) -> dict[str, str]:
    checks = {"database": lambda: check_database(runtime), "storage": runtime.storage.check}
    checks.update(runtime.readiness_checks)
    results: dict[str, str] = {}
    for name, check in checks.items():
        try:
            check()
            results[name] = "ok"
        except Exception as exc:
            results[name] = f"{type(exc).__name__}: {exc}".splitlines()[0][:300]
    return results

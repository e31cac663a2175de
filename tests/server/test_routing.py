"""A request holds a database connection only while a thread runs its work: many more requests
than the pool has connections and the thread pool has threads are all answered."""

from __future__ import annotations

import asyncio
import collections
import importlib
import pkgutil
from typing import Any

import anyio.to_thread
import httpx
from fastapi import APIRouter

import server
from server.app import create_app
from server.config import Settings
from server.routing import CommittingRoute
from server.runtime import Runtime

from .helpers import assert_problem
from .testclient import TestClient

REQUESTS = 200


def test_every_route_commits_in_its_own_thread() -> None:
    routers = [
        value
        for module in pkgutil.walk_packages(server.__path__, "server.")
        if not module.name.endswith("__main__")  # importing it runs the command
        for value in vars(importlib.import_module(module.name)).values()
        if isinstance(value, APIRouter)
    ]
    routes = [route for router in routers for route in router.routes]
    assert len(routers) >= 11 and len(routes) > 30
    assert [route.path for route in routes if not isinstance(route, CommittingRoute)] == []


def test_requests_beyond_the_pool_and_the_threads_are_all_answered(
    settings: Settings, client: TestClient, auth: dict[str, str], surgery_id: str
) -> None:
    """200 requests at once, token-checked, reading the path's surgery and writing it, on 2
    connections and 3 threads. A request that held its connection while it waited for a thread
    would leave the threads waiting for connections until the pool's timeout answered 503."""
    app = create_app(settings.model_copy(update={
        "db_pool_size": 1, "db_pool_timeout_s": 5.0, "migrate_on_startup": False,
    }))
    requests: list[tuple[str, str, dict[str, Any] | None]] = [
        ("GET", "/v1/surgeries", None),
        ("GET", f"/v1/surgeries/{surgery_id}", None),
        ("GET", f"/v1/surgeries/{surgery_id}/calibration", None),
        ("PATCH", f"/v1/surgeries/{surgery_id}", {"auto_retrain_after": 3}),
    ]

    async def run() -> list[int]:
        anyio.to_thread.current_default_thread_limiter().total_tokens = 3  # this event loop's
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://testserver", headers=auth) as http:
            answers = await asyncio.gather(*(
                http.request(method, path, json=body)
                for method, path, body in (requests[i % len(requests)] for i in range(REQUESTS))
            ))
        return [answer.status_code for answer in answers]

    try:
        statuses = asyncio.run(run())
    finally:
        app.state.runtime.close()
    assert collections.Counter(statuses) == {200: REQUESTS}


def test_the_database_pool_is_the_settings_size(settings: Settings) -> None:
    runtime = Runtime.from_settings(settings.model_copy(update={"db_pool_size": 7, "db_pool_timeout_s": 4.0}))
    try:
        pool = runtime.engine.pool
        assert (pool.size(), pool._max_overflow, pool._timeout) == (7, 7, 4.0)  # type: ignore[attr-defined]
    finally:
        runtime.close()


def test_a_request_finding_every_connection_taken_is_answered_503(
    settings: Settings, client: TestClient, auth: dict[str, str]
) -> None:
    app = create_app(settings.model_copy(update={
        "db_pool_size": 1, "db_pool_timeout_s": 0.5, "migrate_on_startup": False,
    }))
    runtime: Runtime = app.state.runtime
    held = [runtime.engine.connect() for _ in range(2)]  # the pool's one and its one more
    try:
        with TestClient(app) as busy:  # its lifespan closes the runtime
            answer = busy.get("/v1/surgeries", headers=auth)
    finally:
        for connection in held:
            connection.close()
    assert_problem(answer, 503, "database-busy", "SSTS_DB_POOL_SIZE")
    assert answer.headers["Retry-After"] == "2"

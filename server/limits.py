"""At most `max_requests` requests are handled at once; the rest wait their turn, holding nothing.

Why: a request holds its database connection from its first query (the token check) to its
commit, across several hops through the thread pool. With more requests in flight than the
pool has connections, requests holding connections can wait for threads while the threads
wait for connections, until the pool's timeout fails them. Queueing requests before they
start keeps every in-flight request within the pool (`pool_size` = `max_requests`) and the
thread pool (larger), so none waits on the other; under load the queue is where time goes.
The health checks skip the queue: they touch no database (`/healthz`) or their own
connection (`/readyz`), and must answer while the service is saturated.
"""

from __future__ import annotations

import asyncio

from starlette.types import ASGIApp, Receive, Scope, Send

UNQUEUED_PATHS = frozenset({"/healthz", "/readyz"})


class ConcurrencyLimit:
    def __init__(self, app: ASGIApp, max_requests: int) -> None:
        self.app = app
        self.max_requests = max_requests
        self._slots: asyncio.Semaphore | None = None  # made in the server's event loop

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["path"] in UNQUEUED_PATHS:
            await self.app(scope, receive, send)
            return
        if self._slots is None:
            self._slots = asyncio.Semaphore(self.max_requests)
        async with self._slots:
            await self.app(scope, receive, send)

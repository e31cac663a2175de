"""At most `max_requests` requests are handled at once; the rest wait their turn, holding nothing.

Why: a request holds its database connection from its first query (the token check) to its
commit, across several hops through the thread pool. With more requests in flight than the
pool has connections, requests holding connections can wait for threads while the threads
wait for connections, until the pool's timeout fails them. Queueing requests before they
start keeps every in-flight request within the pool (`pool_size` = `max_requests`) and the
thread pool (larger), so none waits on the other; under load the queue is where time goes.
The health checks skip the queue: they touch no database (`/healthz`) or their own
connection (`/readyz`), and must answer while the service is saturated. The export lane
(server/exports/lane.py) shares the slots and holds one only while it builds its answer, not
while a megabyte body drains to a slow or busy client.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from starlette.types import ASGIApp, Receive, Scope, Send

UNQUEUED_PATHS = frozenset({"/healthz", "/readyz"})


class RequestSlots:
    """At most `size` holders at once; the others wait in the event loop."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._semaphore: asyncio.Semaphore | None = None  # made in the server's event loop

    @asynccontextmanager
    async def held(self) -> AsyncIterator[None]:
        if self._semaphore is None:
            self._semaphore = asyncio.Semaphore(self.size)
        async with self._semaphore:
            yield


class ConcurrencyLimit:
    def __init__(self, app: ASGIApp, slots: RequestSlots) -> None:
        self.app = app
        self.slots = slots

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["path"] in UNQUEUED_PATHS:
            await self.app(scope, receive, send)
            return
        async with self.slots.held():
            await self.app(scope, receive, send)

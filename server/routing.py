"""A request holds a database connection only while one of its thread-pool hops runs.

FastAPI runs each sync dependency and a sync route function in a hop of its own, and commits
`SessionDep` in another (after the answer is validated, in more hops). A request that kept its
connection from the token check to that commit would hold it while it waits for a thread; with
more requests in flight than the pool has connections, the threads can all wait for connections
that requests waiting for threads hold, until the pool's timeout fails them with 500. So no
transaction outlives its hop:

- the dependencies that only read (the token, the path's surgery or result) `commit` before they
  return (server/auth/deps.py, server/surgeries/deps.py);
- a sync route function commits its session in its own thread, before it returns (`CommittingRoute`,
  the route class of every router);
- an async route function commits in its last thread-pool hop, or leaves it to `SessionDep`,
  whose commit waits for no thread (FastAPI gives a dependency's exit a limiter of its own).

The session's objects stay loaded after a commit (`expire_on_commit=False`), so the answer is
built from them without another query.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from typing import Any, TypeVar

from fastapi.routing import APIRoute
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from .db.engine import commit

T = TypeVar("T")


class CommittingRoute(APIRoute):
    """A route whose sync function commits the request's session (`SessionDep`) in its own thread,
    as its last step; a route function that raises commits nothing (`SessionDep` rolls back)."""

    def __init__(self, path: str, endpoint: Callable[..., Any], **kwargs: Any) -> None:
        if not inspect.iscoroutinefunction(inspect.unwrap(endpoint)):
            endpoint = _committing(endpoint)
        super().__init__(path, endpoint, **kwargs)


def _committing(endpoint: Callable[..., Any]) -> Callable[..., Any]:
    # functools.wraps: FastAPI reads the parameters, the answer's type and the name through it.
    @functools.wraps(endpoint)
    def route(**values: Any) -> Any:
        answer = endpoint(**values)
        for value in values.values():
            if isinstance(value, Session):
                commit(value)
        return answer

    return route


async def read_in_one_hop(session: Session, read: Callable[..., T], *args: Any) -> T:
    """`read(session, *args)` in one thread-pool hop that ends the read's transaction: for an async
    route that then streams a body in, holding no connection while it does."""

    def read_then_commit() -> T:
        found = read(session, *args)
        commit(session)
        return found

    return await run_in_threadpool(read_then_commit)

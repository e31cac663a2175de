"""FastAPI dependencies shared by every resource: the runtime, a session per request, storage."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from .config import Settings
from .db.engine import transaction
from .runtime import Runtime
from .storage import Storage

# The largest `offset` of a listing: far past any real count, well inside the databases' 64-bit integers.
MAX_OFFSET = 1_000_000_000

# The plain lookups are `async def`: FastAPI runs a sync dependency in its thread pool, and
# that hop costs more than the lookup (it shows in the exports' latency under load).
async def get_runtime(request: Request) -> Runtime:
    runtime: Runtime = request.app.state.runtime
    return runtime


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]


async def get_settings(runtime: RuntimeDep) -> Settings:
    return runtime.settings


async def get_storage(runtime: RuntimeDep) -> Storage:
    return runtime.storage


def get_session(runtime: RuntimeDep) -> Iterator[Session]:
    """A session committed when the route returns, rolled back when it raises. A sync route commits
    it in its own thread first (server/routing.py); what is left, if anything, commits here."""
    with transaction(runtime.sessions) as session:
        yield session


def public_base_url(request: Request) -> str:
    """The base of every link the server writes: `SSTS_PUBLIC_URL` when set, else the address the
    request came to (after uvicorn's proxy headers)."""
    runtime: Runtime = request.app.state.runtime
    return runtime.settings.public_url or str(request.base_url).rstrip("/")


SettingsDep = Annotated[Settings, Depends(get_settings)]
StorageDep = Annotated[Storage, Depends(get_storage)]
# scope="function": the commit happens before the response is sent, so a client that got
# 201 reads its surgery back on the next request, and a failed commit is a 500, not a lie.
SessionDep = Annotated[Session, Depends(get_session, scope="function")]

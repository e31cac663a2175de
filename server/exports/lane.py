"""A short way in for the exports: `GET /v1/surgeries/{id}/masks` without FastAPI's routing and
dependency solving.

Labelling tools and scripts fetch exports many at once. Once a segmentation's body is cached,
serving it costs less than FastAPI spends matching the route and solving its parameters
(measured in docs/benchmarks.md), so this middleware answers a well-formed export request
itself, through the very function the route calls (`masks_response`), with the same problem+json
for its errors. A request it cannot read exactly as the route would (a missing or malformed
parameter, a header that is not `Bearer <token>`) goes on to FastAPI, which validates it and
documents the route in OpenAPI. It runs ahead of the request limit (server/limits.py) and
takes one of its slots only to build the answer (the query, the cached or rendered body): the
body is sent after the slot is given back, so a few large downloads draining to their clients
do not hold up everyone else's requests.
"""

from __future__ import annotations

import asyncio
import re
import uuid
from urllib.parse import parse_qsl

from starlette.requests import Request
from starlette.responses import Response
from starlette.types import ASGIApp, Receive, Scope, Send

from ..deps import public_base_url
from ..errors import ProblemError, problem_response
from ..limits import RequestSlots
from ..runtime import Runtime
from .endpoints import MasksQuery, masks_response
from .service import NotCached, accepts_gzip

_UUID = r"[0-9a-fA-F]{8}-?[0-9a-fA-F]{4}-?[0-9a-fA-F]{4}-?[0-9a-fA-F]{4}-?[0-9a-fA-F]{12}"
_PATH = re.compile(rf"/v1/surgeries/({_UUID})/masks")
_ID = re.compile(_UUID)
_LINKS = frozenset({"signed", "plain"})


class ExportLane:
    def __init__(self, app: ASGIApp, slots: RequestSlots) -> None:
        self.app = app
        self.slots = slots

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        query = _export_query(scope) if scope["type"] == "http" and scope["method"] == "GET" else None
        if query is None:
            await self.app(scope, receive, send)
            return
        runtime = scope["app"].state.runtime
        base_url = public_base_url(Request(scope))
        async with self.slots.held():
            try:
                response = _answer_from_cache(runtime, query, base_url) if runtime.exports_inline else None
                if response is None:
                    response = await asyncio.get_running_loop().run_in_executor(
                        runtime.export_threads, masks_response, runtime, query, base_url
                    )
            except ProblemError as exc:
                response = problem_response(exc)
        await response(scope, receive, send)


def _answer_from_cache(runtime: Runtime, query: MasksQuery, base_url: str) -> Response | None:
    """The export answered in the event loop, or None when its body is not cached yet. Only
    where the database is SQLite (`Runtime.exports_inline`): its one query is a read of a local
    file, shorter than the hop to a thread and back (measured in docs/benchmarks.md). On a miss
    the thread runs the query again: once per body, the first time it is asked for."""
    try:
        return masks_response(runtime, query, base_url, build_missing=False)
    except NotCached:
        return None


def _export_query(scope: Scope) -> MasksQuery | None:
    """The export request's parameters, or None when FastAPI should read (and validate) them."""
    path, root = scope["path"], scope.get("root_path", "")
    match = _PATH.fullmatch(path[len(root):] if root and path.startswith(root) else path)
    if match is None:
        return None
    authorization = [v for k, v in scope["headers"] if k == b"authorization"]
    if len(authorization) != 1:
        return None
    scheme, _, token = authorization[0].decode("latin-1").partition(" ")
    token = token.strip()
    if scheme.lower() != "bearer" or not token:
        return None  # FastAPI's HTTPBearer reads the header the same way, and answers the rest
    pairs = parse_qsl(scope["query_string"].decode("latin-1"), keep_blank_values=True)
    params = dict(pairs)
    if len(params) != len(pairs) or "format" not in params:
        return None  # repeated or missing parameters: FastAPI's rules and messages
    links = params.get("links", "signed")
    segmentation = params.get("segmentation_id")
    if links not in _LINKS or (segmentation is not None and _ID.fullmatch(segmentation) is None):
        return None
    return MasksQuery(
        token=token, surgery_id=uuid.UUID(match.group(1)), format=params["format"], frames=params.get("frames"),
        segmentation_id=uuid.UUID(segmentation) if segmentation is not None else None, links=links,
        gzipped=accepts_gzip(", ".join(v.decode("latin-1") for k, v in scope["headers"] if k == b"accept-encoding")),
    )

"""The export lane: which requests it answers itself, and that its answers are the route's."""

from __future__ import annotations

import asyncio
import json
import uuid
from typing import Any

import pytest

from server.auth.service import create_token, list_tokens, revoke_token
from server.db.engine import transaction
from server.exports.endpoints import MasksQuery
from server.exports.lane import _export_query
from server.runtime import Runtime

from ..helpers import assert_problem
from ..testclient import TestClient
from .conftest import Segmented

Headers = dict[str, str]
SURGERY = "0b5c1a52-6c38-4c1f-9f55-6a4b2b0f1c7e"


def scope(path: str, query: str = "", headers: list[tuple[bytes, bytes]] | None = None) -> dict[str, Any]:
    return {
        "type": "http", "method": "GET", "path": path, "root_path": "", "query_string": query.encode(),
        "headers": [(b"authorization", b"Bearer ssts_abc")] if headers is None else headers,
    }


def test_the_lane_reads_a_well_formed_export_request() -> None:
    segmentation = "7d1f0e1c-2c4b-4c7d-8f5e-1a2b3c4d5e6f"
    query = _export_query(scope(
        f"/v1/surgeries/{SURGERY}/masks", f"format=coco&frames=0-4&segmentation_id={segmentation}&links=plain",
        [(b"authorization", b"bearer  ssts_abc "), (b"accept-encoding", b"br"), (b"accept-encoding", b"gzip")],
    ))
    assert query == MasksQuery(
        token="ssts_abc", surgery_id=uuid.UUID(SURGERY), format="coco", frames="0-4",
        segmentation_id=uuid.UUID(segmentation), links="plain", gzipped=True,
    )
    plain = _export_query(scope(f"/v1/surgeries/{SURGERY.replace('-', '')}/masks", "format=png-zip&extra=1"))
    assert plain is not None and plain.links == "signed" and plain.frames is None and not plain.gzipped
    # An unknown format is ours to refuse (the same 400 the route gives), not FastAPI's.
    assert _export_query(scope(f"/v1/surgeries/{SURGERY}/masks", "format=yolo")) is not None


@pytest.mark.parametrize(
    ("path", "query", "headers"),
    [
        (f"/v1/surgeries/{SURGERY}/masks", "", None),  # no format: FastAPI's 422
        (f"/v1/surgeries/{SURGERY}/masks", "format=coco&format=cvat", None),  # repeated
        (f"/v1/surgeries/{SURGERY}/masks", "format=coco&links=none", None),
        (f"/v1/surgeries/{SURGERY}/masks", "format=coco&segmentation_id=latest", None),
        ("/v1/surgeries/not-a-uuid/masks", "format=coco", None),
        (f"/v1/surgeries/{SURGERY}/masks/extra", "format=coco", None),
        (f"/v1/surgeries/{SURGERY}/frames/0.jpg", "", None),
        (f"/v1/surgeries/{SURGERY}/masks", "format=coco", []),  # no token: FastAPI's 401
        (f"/v1/surgeries/{SURGERY}/masks", "format=coco", [(b"authorization", b"Basic dTpw")]),
        (f"/v1/surgeries/{SURGERY}/masks", "format=coco", [(b"authorization", b"Bearer ")]),
        (f"/v1/surgeries/{SURGERY}/masks", "format=coco", [(b"authorization", b"Bearer a")] * 2),
    ],
)
def test_the_lane_leaves_the_rest_to_fastapi(path: str, query: str, headers: list[tuple[bytes, bytes]] | None) -> None:
    assert _export_query(scope(path, query, headers)) is None


def test_the_lane_keeps_to_the_root_path() -> None:
    behind_proxy = scope(f"/ssts/v1/surgeries/{SURGERY}/masks", "format=cvat")
    behind_proxy["root_path"] = "/ssts"
    assert _export_query(behind_proxy) is not None


@pytest.mark.parametrize("fmt", ["png-zip", "coco", "labelstudio", "cvat", "cvat-mask", "cvat-video", "dataset"])
@pytest.mark.parametrize("encoding", ["identity", "gzip"])
def test_lane_and_route_answer_alike(
    client: TestClient, auth: Headers, segmented: Segmented, fmt: str, encoding: str
) -> None:
    url = f"/v1/surgeries/{segmented.surgery_id}/masks"
    headers = {**auth, "Accept-Encoding": encoding}
    by_lane = client.get(url, params={"format": fmt}, headers=headers)
    # A repeated parameter is FastAPI's to read (it takes the last): the same request by the route.
    by_route = client.get(f"{url}?format={fmt}&format={fmt}", headers=headers)
    assert by_lane.status_code == by_route.status_code == 200
    assert by_lane.headers == by_route.headers
    assert by_lane.content == by_route.content


@pytest.mark.parametrize(
    ("query", "status", "slug"),
    [("format=yolo", 400, "export-format-unknown"), ("format=cvat&frames=3-6", 409, "frames-not-segmented"),
     ("format=coco&segmentation_id=00000000-0000-4000-8000-000000000000", 404, "segmentation-not-found")],
)
def test_lane_and_route_refuse_alike(
    client: TestClient, auth: Headers, segmented: Segmented, query: str, status: int, slug: str
) -> None:
    url = f"/v1/surgeries/{segmented.surgery_id}/masks"
    by_lane = client.get(f"{url}?{query}", headers=auth)
    by_route = client.get(f"{url}?{query}&{query}", headers=auth)
    assert assert_problem(by_lane, status, slug) == assert_problem(by_route, status, slug)


def test_a_revoked_or_unknown_token_is_401(client: TestClient, runtime: Runtime, segmented: Segmented) -> None:
    with transaction(runtime.sessions) as session:
        secret = create_token(session, "org-a", "to revoke").secret
    url = f"/v1/surgeries/{segmented.surgery_id}/masks?format=coco"
    assert client.get(url, headers={"Authorization": f"Bearer {secret}"}).status_code == 200
    with transaction(runtime.sessions) as session:
        token = next(t for t in list_tokens(session, "org-a") if t.name == "to revoke")
        revoke_token(session, token.id)
    revoked = client.get(url, headers={"Authorization": f"Bearer {secret}"})
    assert_problem(revoked, 401, "token-invalid", f"{secret[:11]}... was revoked")
    unknown = client.get(url, headers={"Authorization": "Bearer ssts_not-a-token"})
    assert_problem(unknown, 401, "token-invalid", "not known", "ssts token create")


def test_the_lane_runs_ahead_of_the_request_limit(client: TestClient) -> None:
    from server.exports.lane import ExportLane
    from server.limits import ConcurrencyLimit

    order = [m.cls for m in client.app.user_middleware]  # type: ignore[attr-defined]
    # Starlette runs the first of user_middleware outermost.
    assert order.index(ExportLane) < order.index(ConcurrencyLimit)
    lane, limit = (client.app.user_middleware[order.index(c)] for c in (ExportLane, ConcurrencyLimit))  # type: ignore[attr-defined]
    assert lane.kwargs["slots"] is limit.kwargs["slots"]


def test_an_export_sends_its_body_after_giving_its_slot_back(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    """With one slot, a download whose client has not read the body yet leaves the slot free."""
    from server.exports.lane import ExportLane
    from server.limits import RequestSlots

    slots = RequestSlots(1)
    passed_on: list[str] = []

    async def fastapi(scope: dict[str, Any], receive: Any, send: Any) -> None:
        passed_on.append(scope["path"])

    lane = ExportLane(fastapi, slots)
    request = {
        **scope(f"/v1/surgeries/{segmented.surgery_id}/masks", "format=coco",
                [(b"authorization", auth["Authorization"].encode()), (b"host", b"testserver")]),
        "app": client.app, "scheme": "http", "server": ("testserver", 80),
    }

    async def run() -> tuple[int, bytes]:
        reading = asyncio.Event()
        sent: list[dict[str, Any]] = []

        async def slow_client(message: dict[str, Any]) -> None:
            sent.append(message)
            if message["type"] == "http.response.body":
                reading.set()
                await asyncio.sleep(0.2)  # a client draining a large body

        async def receive() -> dict[str, Any]:
            return {"type": "http.request", "body": b"", "more_body": False}

        download = asyncio.create_task(lane(request, receive, slow_client))
        await asyncio.wait_for(reading.wait(), 10)
        async with asyncio.timeout(0.05):  # the slot is free while the body is on its way
            async with slots.held():
                pass
        await download
        return sent[0]["status"], sent[-1]["body"]

    status, body = asyncio.run(run())
    assert status == 200 and json.loads(body)["images"] and passed_on == []


def test_a_cached_export_is_answered_in_the_event_loop_only_on_sqlite(
    client: TestClient, auth: Headers, segmented: Segmented, runtime: Runtime
) -> None:
    from concurrent.futures import ThreadPoolExecutor

    class Counting(ThreadPoolExecutor):
        submitted = 0

        def submit(self, *args: Any, **kwargs: Any) -> Any:
            Counting.submitted += 1
            return super().submit(*args, **kwargs)

    threads, runtime.export_threads = runtime.export_threads, Counting(2)
    try:
        url = f"/v1/surgeries/{segmented.surgery_id}/masks?format=cvat"
        first = client.get(url, headers=auth)  # renders and caches the body on a thread
        assert first.status_code == 200 and Counting.submitted == 1
        again = client.get(url, headers=auth)
        assert again.content == first.content
        inline = runtime.engine.dialect.name == "sqlite"
        assert runtime.exports_inline is inline
        assert Counting.submitted == (1 if inline else 2)
        # The inline answer still runs the query: an unknown token is refused there too.
        refused = client.get(url, headers={"Authorization": "Bearer ssts_not-a-token"})
        assert_problem(refused, 401, "token-invalid", "not known")
        assert Counting.submitted == (1 if inline else 3)
    finally:
        runtime.export_threads.shutdown()
        runtime.export_threads = threads


def test_a_dataset_is_never_built_in_the_event_loop(
    client: TestClient, auth: Headers, segmented: Segmented, runtime: Runtime
) -> None:
    """It decodes the video: every request goes to a thread, the cached encodings notwithstanding
    (on SQLite, where a cached body would be answered inline)."""
    from concurrent.futures import ThreadPoolExecutor

    class Counting(ThreadPoolExecutor):
        submitted = 0

        def submit(self, *args: Any, **kwargs: Any) -> Any:
            Counting.submitted += 1
            return super().submit(*args, **kwargs)

    threads, runtime.export_threads = runtime.export_threads, Counting(2)
    try:
        url = f"/v1/surgeries/{segmented.surgery_id}/masks?format=dataset&frames=0-1"
        assert client.get(url.replace("dataset", "coco"), headers=auth).status_code == 200  # encodings cached
        Counting.submitted = 0
        for _ in range(2):
            assert client.get(url, headers=auth).status_code == 200
        assert Counting.submitted == 2
    finally:
        runtime.export_threads.shutdown()
        runtime.export_threads = threads

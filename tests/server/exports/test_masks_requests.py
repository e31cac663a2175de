"""The masks export as clients ask for it: how the route reads its parameters and headers, what it
answers a malformed request, a repeated parameter and a revoked token, and that a client slow to
read its download holds up no one else."""

from __future__ import annotations

import asyncio
import json
from typing import Any

import pytest

from server.app import create_app
from server.auth.service import create_token, list_tokens, revoke_token
from server.config import Settings
from server.db.engine import transaction
from server.runtime import Runtime

from ..helpers import assert_problem
from ..testclient import TestClient
from .conftest import Segmented

Headers = dict[str, str]
FORMATS = ["png-zip", "coco", "labelstudio", "cvat", "cvat-mask", "cvat-video", "dataset"]


def test_the_route_reads_the_request_as_http_allows(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    """A lower-case scheme and spaces around the token, the surgery's id without its hyphens,
    Accept-Encoding in two headers, an unknown parameter: read as the plain request."""
    token = auth["Authorization"].removeprefix("Bearer ")
    plain = client.get(f"/v1/surgeries/{segmented.surgery_id}/masks",
                       params={"format": "coco", "frames": "0,1", "segmentation_id": segmented.segmentation_id,
                               "links": "plain"}, headers={**auth, "Accept-Encoding": "gzip"})
    assert plain.status_code == 200 and plain.headers["content-encoding"] == "gzip"
    url = (f"/v1/surgeries/{segmented.surgery_id.replace('-', '')}/masks?format=coco&frames=0,1"
           f"&segmentation_id={segmented.segmentation_id}&links=plain&extra=1")
    headers = [("Authorization", f"bearer  {token} "), ("Accept-Encoding", "br"), ("Accept-Encoding", "gzip")]
    loose = client.get(url, headers=headers)
    assert loose.status_code == 200, loose.text
    assert loose.headers["content-encoding"] == "gzip"
    assert loose.content == plain.content


@pytest.mark.parametrize(
    ("path", "query", "headers", "status"),
    [
        ("masks", "", None, 422),  # no format
        ("masks", "format=coco&links=none", None, 422),
        ("masks", "format=coco&segmentation_id=latest", None, 422),
        ("masks/extra", "format=coco", None, 404),
        ("masks", "format=coco", {}, 401),  # no token
        ("masks", "format=coco", {"Authorization": "Basic dTpw"}, 401),
        ("masks", "format=coco", {"Authorization": "Bearer "}, 401),
    ],
)
def test_a_malformed_request_is_a_problem(
    client: TestClient, auth: Headers, segmented: Segmented, path: str, query: str, headers: Headers | None,
    status: int,
) -> None:
    response = client.get(f"/v1/surgeries/{segmented.surgery_id}/{path}?{query}",
                          headers=auth if headers is None else headers)
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith("application/problem+json")


def test_a_surgery_id_that_is_not_one_is_422(client: TestClient, auth: Headers) -> None:
    response = client.get("/v1/surgeries/not-a-uuid/masks?format=coco", headers=auth)
    assert response.status_code == 422 and response.headers["content-type"].startswith("application/problem+json")


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("encoding", ["identity", "gzip"])
def test_a_repeated_parameter_answers_as_the_last(
    client: TestClient, auth: Headers, segmented: Segmented, fmt: str, encoding: str
) -> None:
    """Every format both ways, asked for twice (the second from the cache): the same answer, and
    the same as with its parameter repeated (FastAPI reads the last)."""
    url = f"/v1/surgeries/{segmented.surgery_id}/masks"
    headers = {**auth, "Accept-Encoding": encoding}
    first = client.get(url, params={"format": fmt}, headers=headers)
    again = client.get(url, params={"format": fmt}, headers=headers)
    repeated = client.get(f"{url}?format=yolo&format={fmt}", headers=headers)
    assert first.status_code == again.status_code == repeated.status_code == 200
    assert first.headers == again.headers == repeated.headers
    assert first.content == again.content == repeated.content
    assert first.headers["content-disposition"].startswith(f'attachment; filename="surgery-{segmented.surgery_id}-v')
    assert "Accept-Encoding" in first.headers["vary"]
    gzipped = encoding == "gzip" and fmt != "dataset"  # the dataset's PNGs are not compressed again
    assert first.headers.get("content-encoding") == ("gzip" if gzipped else None)


@pytest.mark.parametrize(
    ("query", "status", "slug"),
    [("format=yolo", 400, "export-format-unknown"), ("format=cvat&frames=3-6", 409, "frames-not-segmented"),
     ("format=coco&segmentation_id=00000000-0000-4000-8000-000000000000", 404, "segmentation-not-found")],
)
def test_refusals_are_the_same_with_a_repeated_parameter(
    client: TestClient, auth: Headers, segmented: Segmented, query: str, status: int, slug: str
) -> None:
    url = f"/v1/surgeries/{segmented.surgery_id}/masks"
    once = client.get(f"{url}?{query}", headers=auth)
    twice = client.get(f"{url}?{query}&{query}", headers=auth)
    assert assert_problem(once, status, slug) == assert_problem(twice, status, slug)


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


def test_a_download_not_read_yet_holds_up_no_other_request(
    settings: Settings, client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    """With one database connection (SSTS_DB_POOL_SIZE=1): while a client has not read an export's
    body, another request is answered."""
    app = create_app(settings.model_copy(update={"db_pool_size": 1, "migrate_on_startup": False}))
    authorization = auth["Authorization"].encode()

    def request(path: str, query: str = "") -> dict[str, Any]:
        return {
            "type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "GET", "scheme": "http",
            "path": path, "raw_path": path.encode(), "root_path": "", "query_string": query.encode(),
            "headers": [(b"host", b"testserver"), (b"authorization", authorization)],
            "server": ("testserver", 80), "client": ("127.0.0.1", 50000),
        }

    async def receive() -> dict[str, Any]:
        return {"type": "http.request", "body": b"", "more_body": False}

    async def run() -> tuple[int, bytes, int]:
        reading, read = asyncio.Event(), asyncio.Event()
        sent: list[dict[str, Any]] = []

        async def slow_client(message: dict[str, Any]) -> None:
            sent.append(message)
            if message["type"] == "http.response.body":
                reading.set()
                await read.wait()  # the client has not read the body yet

        other: list[dict[str, Any]] = []

        async def quick_client(message: dict[str, Any]) -> None:
            other.append(message)

        download = asyncio.create_task(
            app(request(f"/v1/surgeries/{segmented.surgery_id}/masks", "format=coco"), receive, slow_client))
        await asyncio.wait_for(reading.wait(), 30)
        await asyncio.wait_for(app(request("/v1/surgeries"), receive, quick_client), 10)
        read.set()
        await download
        return sent[0]["status"], sent[-1]["body"], other[0]["status"]

    status, body, other_status = asyncio.run(run())
    assert status == 200 and json.loads(body)["images"]
    assert other_status == 200

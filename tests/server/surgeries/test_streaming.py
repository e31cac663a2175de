"""Uploads stream: bodies arrive in pieces (httpx's ASGI transport sends them so; TestClient would not)
and the server never holds one whole in memory."""

from __future__ import annotations

import tracemalloc
from collections.abc import AsyncIterator

import anyio
import httpx

from server.runtime import Runtime
from server.storage import LocalStorage

from ..helpers import Inputs, assert_problem, stored_files, upload_count
from ..testclient import TestClient

MiB = 1024 * 1024


async def _put(client: TestClient, url: str, chunks: AsyncIterator[bytes], headers: dict[str, str]) -> httpx.Response:
    transport = httpx.ASGITransport(app=client.app)
    async with httpx.AsyncClient(transport=transport, base_url="http://testserver") as http:
        return await http.put(url, content=chunks, headers=headers)


def put_streamed(client: TestClient, url: str, pieces: list[bytes] | int, headers: dict[str, str]) -> httpx.Response:
    """PUT a body sent piece by piece: the given pieces, or that many MiB of zeros made on the fly."""

    async def chunks() -> AsyncIterator[bytes]:
        if isinstance(pieces, int):
            for _ in range(pieces):
                yield bytes(MiB)
        else:
            for piece in pieces:
                yield piece

    async def run() -> httpx.Response:
        return await _put(client, url, chunks(), headers)

    return anyio.run(run)


def test_a_large_body_is_never_held_whole(
    client: TestClient, runtime: Runtime, storage: LocalStorage, auth: dict[str, str], surgery_id: str
) -> None:
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        response = put_streamed(client, f"/v1/surgeries/{surgery_id}/video", 48, auth)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # 48 MiB went to the staging file; the process held a few pieces of 1 MiB at a time.
    assert_problem(response, 422, "video-unreadable", "cannot open as a video")
    assert response.json()["size_bytes"] == 48 * MiB
    assert peak < 12 * MiB, f"peak Python memory {peak / MiB:.1f} MiB for a 48 MiB upload"
    assert upload_count(runtime) == 0
    assert stored_files(storage) == []


def test_video_in_small_pieces(client: TestClient, auth: dict[str, str], surgery_id: str, inputs: Inputs) -> None:
    pieces = [inputs.video[i : i + 10_000] for i in range(0, len(inputs.video), 10_000)]
    response = put_streamed(client, f"/v1/surgeries/{surgery_id}/video", pieces, auth)
    assert response.status_code == 200, response.text
    assert response.json()["size_bytes"] == len(inputs.video)


def test_multipart_in_pieces_that_split_the_boundary(
    client: TestClient, auth: dict[str, str], surgery_id: str, inputs: Inputs
) -> None:
    boundary = b"----ssts-test-boundary"
    body = (
        b"--" + boundary + b'\r\nContent-Disposition: form-data; name="comment"\r\n\r\nfirst try\r\n'
        b"--" + boundary + b'\r\nContent-Disposition: form-data; name="file"; filename="joints.csv"\r\n'
        b"Content-Type: text/csv\r\n\r\n" + inputs.joints + b"\r\n--" + boundary + b"--\r\n"
    )
    pieces = [body[i : i + 7] for i in range(0, len(body), 7)]  # 7 bytes: boundaries fall across pieces
    headers = {**auth, "content-type": f"multipart/form-data; boundary={boundary.decode()}"}
    response = put_streamed(client, f"/v1/surgeries/{surgery_id}/joints", pieces, headers)
    assert response.status_code == 200, response.text
    body_json = response.json()
    assert body_json["size_bytes"] == len(inputs.joints)
    assert (body_json["filename"], body_json["content_type"]) == ("joints.csv", "text/csv")

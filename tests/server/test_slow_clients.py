"""Slow clients against a real uvicorn server: bodies that trickle hold no database connection, are cut
with 408 when too slow, and one token streams only a few uploads at once.

The clients are raw sockets that send a few bytes at a time, as a slow link or a slowloris
attack does; the server is uvicorn in a thread, serving the app on the suite's database.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest
from fastapi import FastAPI

from server.app import create_app
from server.auth.service import hash_token
from server.config import Settings
from server.limits import UploadTurns
from server.runtime import Runtime
from server.storage import LocalStorage

from .exports import conftest as export_fixtures
from .exports.conftest import Segmented
from .helpers import stored_files
from .live import Live, Trickle, live_server, request_head, send_slowly, status_of
from .testclient import TestClient

# The exports' fixtures: a surgery with its video and a stored segmentation.
video_surgery = export_fixtures.video_surgery
segmented = export_fixtures.segmented

Headers = dict[str, str]
# Far longer than any of these requests takes here (milliseconds): a request that waits for a
# connection held by a trickling body waits for as long as that body lasts.
USUAL_S = 3.0
# How long to wait for an answer the server owes at once (a refusal): a busy machine may take
# seconds, and the wait ends as soon as it comes.
ANSWER_S = 30.0


@pytest.fixture
def live_app(settings: Settings, client: TestClient) -> FastAPI:
    """The app with two database connections (SSTS_DB_POOL_SIZE=1) and its default limits (2 uploads per
    token), on the suite's database."""
    return create_app(settings.model_copy(update={"db_pool_size": 1, "migrate_on_startup": False}))


@pytest.fixture
def live(live_app: FastAPI) -> Iterator[Live]:
    with live_server(live_app) as server:
        yield server


def _wait_for_uploads(app: FastAPI, token: str, count: int) -> None:
    """Until the server streams `count` uploads of the token (their turns taken)."""
    turns: UploadTurns = app.state.upload_turns
    deadline = time.monotonic() + 30
    while turns.in_flight(hash_token(token)) != count:
        assert time.monotonic() < deadline, f"the server streams {turns.in_flight(hash_token(token))} uploads"
        time.sleep(0.02)


def _timeouts(settings: Settings, rate_window_s: float) -> Iterator[Live]:
    update = {"migrate_on_startup": False, "body_idle_timeout_s": 1.0, "body_rate_window_s": rate_window_s,
              "body_min_rate_bytes_s": 1000}
    with live_server(create_app(settings.model_copy(update=update))) as server:
        yield server


@pytest.fixture
def impatient(settings: Settings, client: TestClient) -> Iterator[Live]:
    """The app with a 1 s idle timeout and a minimum of 1000 bytes/s over 1 s windows."""
    yield from _timeouts(settings, rate_window_s=1.0)


@pytest.fixture
def idle_only(settings: Settings, client: TestClient) -> Iterator[Live]:
    """The 1 s idle timeout alone: a rate window too long to end within a test. (With 1 s
    windows, a first piece that a loaded machine delivers a second late is refused by the
    rate, not the silence after it.)"""
    yield from _timeouts(settings, rate_window_s=3600.0)


def _new_surgery(client: TestClient, headers: Headers, description: dict[str, Any]) -> str:
    response = client.post("/v1/surgeries", json=description, headers=headers)
    assert response.status_code == 201, response.text
    return str(response.json()["id"])


def _upload(live: Live, token: str, surgery_id: str, length: int = 10_000_000) -> Trickle:
    head = request_head("PUT", f"/v1/surgeries/{surgery_id}/video",
                        {"Authorization": f"Bearer {token}", "Content-Type": "video/mp4"}, length)
    return Trickle(live, head).start()


def test_trickling_bodies_do_not_hold_up_other_requests(
    live: Live, client: TestClient, make_token: Callable[..., str], description: dict[str, Any],
    auth: Headers, segmented: Segmented,
) -> None:
    trickles: list[Trickle] = []
    try:
        for org in range(4):  # 8 uploads, two per token: four times the database connections
            token = make_token(f"slow-{org}")
            surgery = _new_surgery(client, {"Authorization": f"Bearer {token}"}, description)
            trickles += [_upload(live, token, surgery), _upload(live, token, surgery)]
        for _ in range(4):  # and surgery descriptions that trickle in too
            head = request_head("POST", "/v1/surgeries", {**auth, "Content-Type": "application/json"}, 100_000)
            trickles.append(Trickle(live, head).start())
        time.sleep(1.0)  # every one is past its token check and streaming
        assert all(t.answer == b"" for t in trickles), [t.answer[:80] for t in trickles]

        with httpx.Client(base_url=live.url, headers=auth, timeout=USUAL_S) as api:
            for path in ("/healthz", "/readyz", "/v1/surgeries", f"/v1/surgeries/{segmented.surgery_id}",
                         f"/v1/surgeries/{segmented.surgery_id}/masks?format=coco"):
                started = time.monotonic()
                response = api.get(path)
                assert response.status_code == 200, (path, response.text)
                assert time.monotonic() - started < USUAL_S, path
        assert all(t.answer == b"" for t in trickles)  # still streaming, none refused
    finally:
        for trickle in trickles:
            trickle.stop()


def test_a_token_streams_two_uploads_at_once(
    live_app: FastAPI, live: Live, client: TestClient, make_token: Callable[..., str],
    description: dict[str, Any], runtime: Runtime, storage: LocalStorage,
) -> None:
    token = make_token("uploader")
    surgery = _new_surgery(client, {"Authorization": f"Bearer {token}"}, description)
    trickles = [_upload(live, token, surgery), _upload(live, token, surgery)]
    try:
        _wait_for_uploads(live_app, token, 2)
        third = _upload(live, token, surgery)
        answer = third.wait_answer(ANSWER_S)
        assert status_of(answer) == 429, answer[:300]
        head, _, body = answer.partition(b"\r\n\r\n")
        assert b"retry-after: 5" in head.lower()
        assert b"application/problem+json" in head
        problem = json.loads(body)
        assert problem["type"] == "/problems/too-many-uploads"
        assert "SSTS_MAX_UPLOADS_PER_TOKEN" in problem["detail"]
        third.stop()
        # Another token is not held back by this one's.
        other = make_token("uploader-2")
        other_surgery = _new_surgery(client, {"Authorization": f"Bearer {other}"}, description)
        fourth = _upload(live, other, other_surgery)
        _wait_for_uploads(live_app, other, 1)
        assert fourth.answer == b""
        fourth.stop()
    finally:
        for trickle in trickles:
            trickle.stop()
    # An upload that ended frees its turn: the token may upload again.
    _wait_for_uploads(live_app, token, 0)
    with httpx.Client(base_url=live.url, headers={"Authorization": f"Bearer {token}"}) as api:
        response = api.put(f"/v1/surgeries/{surgery}/joints", content=b"time_s\n")
        assert response.status_code == 422, response.text  # refused by the parser, not by the turns


def _problem(answer: bytes) -> tuple[bytes, dict[str, Any]]:
    head, _, body = answer.partition(b"\r\n\r\n")
    return head.lower(), json.loads(body)


def test_an_upload_that_stops_sending_is_refused_and_leaves_nothing(
    idle_only: Live, surgery_id: str, auth: Headers, storage: LocalStorage,
) -> None:
    token = auth["Authorization"].removeprefix("Bearer ")
    upload = _upload(idle_only, token, surgery_id)
    upload.every = 3600.0  # one piece, then silence
    answer = upload.wait_answer(ANSWER_S)
    upload.stop()
    assert status_of(answer) == 408, answer[:300]
    head, problem = _problem(answer)
    assert b"connection: close" in head
    assert problem["type"] == "/problems/request-body-timeout"
    assert "sent nothing for 1 s" in problem["detail"]
    assert stored_files(storage) == []  # the staging file is gone


def test_an_upload_below_the_minimum_rate_is_refused_and_leaves_nothing(
    impatient: Live, surgery_id: str, auth: Headers, storage: LocalStorage,
) -> None:
    token = auth["Authorization"].removeprefix("Bearer ")
    upload = _upload(impatient, token, surgery_id)  # 100 bytes/s, under the 1000 of the minimum
    answer = upload.wait_answer(ANSWER_S)
    upload.stop()
    assert status_of(answer) == 408, answer[:300]
    _, problem = _problem(answer)
    assert "below this server's minimum of 1000 bytes/s" in problem["detail"]
    assert stored_files(storage) == []


def test_a_json_body_that_trickles_is_refused(impatient: Live, auth: Headers) -> None:
    head = request_head("POST", "/v1/surgeries", {**auth, "Content-Type": "application/json"}, 5000)
    trickle = Trickle(impatient, head).start()
    answer = trickle.wait_answer(ANSWER_S)
    trickle.stop()
    assert status_of(answer) == 408, answer[:300]
    assert _problem(answer)[1]["type"] == "/problems/request-body-timeout"


def test_a_body_at_a_good_pace_is_taken(impatient: Live, auth: Headers) -> None:
    # About 2000 bytes/s in pieces of 100, above the minimum: a slow but steady client is served.
    head = request_head("POST", "/v1/surgeries", {**auth, "Content-Type": "application/json"}, None)
    document = json.dumps({"name": "x"}).encode() + b" " * 3000
    pieces = [document[i : i + 100] for i in range(0, len(document), 100)]
    answer = send_slowly(impatient, head, [b"%x\r\n%s\r\n" % (len(p), p) for p in pieces] + [b"0\r\n\r\n"], 0.05)
    assert status_of(answer) == 422, answer[:300]  # read to the end, then judged by the parser
    assert _problem(answer)[1]["type"] == "/problems/surgery-description-invalid"


def test_a_chunked_body_without_a_length_is_cut_at_the_limit_as_it_is_read(
    live: Live, auth: Headers, surgery_id: str
) -> None:
    # Chunks of 64 KiB that never end: a server that read the body whole before judging its size
    # would never answer.
    head = request_head("POST", f"/v1/surgeries/{surgery_id}/jobs", {**auth, "Content-Type": "application/json"},
                        None)
    piece = b"%x\r\n%s\r\n" % (65536, b" " * 65536)
    endless = Trickle(live, head, piece=piece, every=0.01).start()
    answer = endless.wait_answer(ANSWER_S)
    endless.stop()
    assert status_of(answer) == 413, answer[:300]
    head_lines, problem = _problem(answer)
    assert b"connection: close" in head_lines
    assert problem["type"] == "/problems/request-too-large"
    assert "limit of 4194304 bytes (SSTS_MAX_BODY_BYTES)" in problem["detail"]

"""The concurrency limit: requests beyond it wait their turn; health checks never wait; an answer
handed over whole holds no slot while it is sent."""

from __future__ import annotations

import asyncio
from typing import Any

from server.config import Settings
from server.limits import ConcurrencyLimit
from server.runtime import Runtime


class _Slow:
    """An ASGI app that takes a while and counts how many requests it handles at once."""

    def __init__(self) -> None:
        self.running = 0
        self.most = 0

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        self.running += 1
        self.most = max(self.most, self.running)
        await asyncio.sleep(0.05)
        self.running -= 1
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": scope["path"].encode()})


async def _request(app: Any, path: str) -> bytes:
    sent: list[dict[str, Any]] = []

    async def receive() -> dict[str, Any]:
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)

    await app({"type": "http", "path": path, "method": "GET"}, receive, send)
    return bytes(sent[-1]["body"])


def test_requests_beyond_the_limit_wait_and_all_are_answered() -> None:
    inner = _Slow()
    app = ConcurrencyLimit(inner, max_requests=3)

    async def run() -> list[bytes]:
        return await asyncio.gather(*(_request(app, f"/v1/surgeries/{i}") for i in range(12)))

    answers = asyncio.run(run())
    assert answers == [f"/v1/surgeries/{i}".encode() for i in range(12)]
    assert inner.most == 3


def test_health_checks_skip_the_queue() -> None:
    inner = _Slow()
    app = ConcurrencyLimit(inner, max_requests=1)

    async def run() -> float:
        busy = [asyncio.create_task(_request(app, "/v1/surgeries")) for _ in range(4)]
        await asyncio.sleep(0.01)
        loop = asyncio.get_running_loop()
        started = loop.time()
        await _request(app, "/healthz")
        took = loop.time() - started
        await asyncio.gather(*busy)
        return took

    assert asyncio.run(run()) < 0.15  # the four queued requests take 0.2 s


class _Answer:
    """An ASGI app that answers at once, its body in `pieces` messages."""

    def __init__(self, pieces: int) -> None:
        self.pieces = pieces

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        await send({"type": "http.response.start", "status": 200, "headers": []})
        for i in range(self.pieces):
            await send({"type": "http.response.body", "body": b"x", "more_body": i < self.pieces - 1})


def _stalled_download_then_another(pieces: int) -> bool:
    """With one slot: whether a request is answered while another's client reads nothing of its answer."""
    app = ConcurrencyLimit(_Answer(pieces), max_requests=1)

    async def run() -> bool:
        reading, done = asyncio.Event(), asyncio.Event()

        async def stalled(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.body":
                reading.set()
                await done.wait()  # a client that reads nothing: the server's write waits

        async def receive() -> dict[str, Any]:
            return {"type": "http.request", "body": b"", "more_body": False}

        download = asyncio.create_task(app({"type": "http", "path": "/v1/masks", "method": "GET"}, receive, stalled))
        await asyncio.wait_for(reading.wait(), 5)
        try:
            await asyncio.wait_for(_request(app, "/v1/surgeries"), 0.5)
            answered = True
        except TimeoutError:
            answered = False
        done.set()
        await download
        return answered

    return asyncio.run(run())


def test_an_answer_in_one_piece_gives_its_slot_back_before_it_is_sent() -> None:
    assert _stalled_download_then_another(pieces=1)


def test_a_streamed_answer_holds_its_slot_until_its_last_piece() -> None:
    """frames.zip decodes the video as it streams: that work stays within the limit."""
    assert not _stalled_download_then_another(pieces=3)


def test_the_database_pool_holds_one_connection_per_request_in_flight(settings: Settings) -> None:
    runtime = Runtime.from_settings(settings.model_copy(update={"max_concurrent_requests": 7}))
    try:
        assert runtime.engine.pool.size() == 7  # type: ignore[attr-defined]
    finally:
        runtime.close()

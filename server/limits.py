"""Limits that keep one client from starving the others: body pace, uploads per token.

Body pace. A body that sends nothing for `idle_s`, or less than `min_rate` bytes a second over
a window, is refused with 408 (`RequestBodyLimits`): the ASGI server itself never times out a
body that trickles. A refusal sent before its request's body was read to the end says
`Connection: close`: the rest of the body is not read, so the connection carries no other
request, and the client learns it from the answer rather than from a reset.

Uploads per token. `UploadTurns` lets one token stream a few uploads at once; one more is
refused with 429 at once, before its body is read.
"""

from __future__ import annotations

import asyncio
from collections.abc import Iterator
from contextlib import contextmanager

from starlette.datastructures import MutableHeaders
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .errors import UPLOAD_RETRY_AFTER_S, TooManyUploads, problem_response, too_large


def may_have_body(scope: Scope) -> bool:
    """Whether the request announces a body (a non-zero Content-Length, or a chunked one)."""
    for name, value in scope.get("headers", ()):
        if name == b"content-length":
            return bool(value.strip() != b"0")
        if name == b"transfer-encoding":
            return True
    return False


class RequestBodyLimits:
    """Refuses with 408 a body that sends nothing for `idle_s`, or less than `min_rate` bytes a second
    over `window_s`; closes the connection of a refusal sent before its body was read to the end;
    renders the framework's plain-text refusal of a declared size over the limit as a problem."""

    def __init__(self, app: ASGIApp, *, idle_s: float, min_rate: int, window_s: float) -> None:
        self.app = app
        self.idle_s = idle_s
        self.min_rate = min_rate
        self.window_s = window_s

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not may_have_body(scope):
            await self.app(scope, receive, send)
            return
        body = _BodyPace(receive, self)
        replaced = False

        async def send_closing(message: Message) -> None:
            nonlocal replaced
            if message["type"] == "http.response.start":
                if _is_framework_size_refusal(message):
                    # Starlette's body limit answers a Content-Length over it with text: ours is a problem.
                    replaced = True
                    refusal = problem_response(too_large(scope))
                    refusal.headers["Connection"] = "close"
                    await refusal(scope, receive, send)
                    return
                if not body.done and message["status"] >= 400:
                    MutableHeaders(scope=message)["Connection"] = "close"
            elif replaced and message["type"] == "http.response.body":
                replaced = message.get("more_body", False)  # the refusal's own text, dropped
                return
            await send(message)

        await self.app(scope, body.receive, send_closing)


def _is_framework_size_refusal(message: Message) -> bool:
    content_type = MutableHeaders(scope=message).get("content-type", "")
    return bool(message["status"] == 413 and content_type.startswith("text/plain"))


class _BodyPace:
    def __init__(self, receive: Receive, limits: RequestBodyLimits) -> None:
        self._receive = receive
        self.limits = limits
        self.done = False
        self._window_start = asyncio.get_running_loop().time()
        self._window_bytes = 0

    async def receive(self) -> Message:
        if self.done:
            return await self._receive()
        idle = self.limits.idle_s
        try:
            async with asyncio.timeout(idle):
                message = await self._receive()
        except TimeoutError:
            raise _too_slow(f"the request body sent nothing for {idle:g} s") from None
        if message["type"] != "http.request" or not message.get("more_body", False):
            self.done = True
            return message
        self._window_bytes += len(message.get("body", b""))
        now = asyncio.get_running_loop().time()
        elapsed = now - self._window_start
        if elapsed >= self.limits.window_s:
            if self._window_bytes < self.limits.min_rate * elapsed:
                rate = self._window_bytes / elapsed
                raise _too_slow(
                    f"the request body arrived at {rate:.0f} bytes/s over the last {elapsed:.0f} s, "
                    f"below this server's minimum of {self.limits.min_rate} bytes/s"
                )
            self._window_start, self._window_bytes = now, 0
        return message


def _too_slow(what: str) -> HTTPException:
    # An HTTPException: FastAPI passes it on from its own body read (any other error becomes a 400);
    # server/errors.py renders it as /problems/request-body-timeout.
    return HTTPException(
        408, f"{what}; send the body without pauses (SSTS_BODY_IDLE_TIMEOUT_S, SSTS_BODY_MIN_RATE_BYTES_S)"
    )


class UploadTurns:
    """At most `per_token` uploads at once per token (keyed by the token's hash); a request beyond
    that is refused at once rather than queued, so that it holds nothing while it waits."""

    def __init__(self, per_token: int) -> None:
        self.per_token = per_token
        self._streaming: dict[str, int] = {}

    def in_flight(self, token_hash: str) -> int:
        """How many uploads the token is sending now."""
        return self._streaming.get(token_hash, 0)

    @contextmanager
    def turn(self, token_hash: str) -> Iterator[None]:
        """Raises TooManyUploads when the token has `per_token` uploads in flight already."""
        count = self._streaming.get(token_hash, 0)
        if count >= self.per_token:
            raise TooManyUploads(
                f"this token is already sending {count} uploads, the most this server takes at once from one "
                f"token (SSTS_MAX_UPLOADS_PER_TOKEN); retry after {UPLOAD_RETRY_AFTER_S} s, when one "
                "has finished",
                limit=self.per_token,
            )
        self._streaming[token_hash] = count + 1
        try:
            yield
        finally:
            left = self._streaming[token_hash] - 1
            if left:
                self._streaming[token_hash] = left
            else:
                del self._streaming[token_hash]

"""A limit on failed authentications per client address: past it, a 401 becomes a 429.

A failed token check is a 401 to a request that sent credentials (an `Authorization` header);
a request without any is told what to send, and not counted. After `max_failures` failed checks
from one client address within `window_s`, the next request from it that fails its check is
answered `429 /problems/too-many-auth-failures` with `Retry-After`, instead of 401, until its
failures in the window fall below the limit again (a 429 given counts as a failure: a client
that does not wait stays refused). A valid token is
never refused: one misconfigured client cannot lock out the others behind the same address (a
proxy, a NAT). Tokens are 32 random bytes, so this is about scripts that hammer with a revoked
or mistyped token, not about guessing. The counts are per API process, in memory: with
`ssts serve --workers N`, an address may fail up to N times the limit before every process
refuses it. The address is the one uvicorn reports: behind a proxy listed in
SSTS_FORWARDED_ALLOW_IPS, the client's own (X-Forwarded-For).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict, deque
from collections.abc import Callable

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from ..errors import problem_response
from .errors import TooManyAuthFailures

# Addresses remembered at most; the least recently failing are forgotten first.
MAX_ADDRESSES = 100_000


def _has_credentials(scope: Scope) -> bool:
    return any(name == b"authorization" for name, _ in scope["headers"])


class AuthFailures:
    """The times of each address's recent failures: at most `max_failures` each, within `window_s`."""

    def __init__(self, max_failures: int, window_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.max_failures = max_failures
        self.window_s = window_s
        self.clock = clock
        self._failures: OrderedDict[str, deque[float]] = OrderedDict()

    def fail(self, address: str) -> float | None:
        """Record a failure of `address`; the seconds it must wait if it is over the limit, else None."""
        now = self.clock()
        times = self._failures.pop(address, None) or deque(maxlen=self.max_failures)
        while times and times[0] <= now - self.window_s:
            times.popleft()
        over = len(times) >= self.max_failures
        times.append(now)  # the oldest drops out once full
        self._failures[address] = times
        if len(self._failures) > MAX_ADDRESSES:
            self._failures.popitem(last=False)
        return times[0] + self.window_s - now if over else None


class AuthFailureLimit:
    """Counts the 401 answers per client address, and turns them into 429 past the limit."""

    def __init__(self, app: ASGIApp, failures: AuthFailures) -> None:
        self.app = app
        self.failures = failures

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        replaced = False

        async def send_or_refuse(message: Message) -> None:
            nonlocal replaced
            if message["type"] == "http.response.start" and message["status"] == 401 and _has_credentials(scope):
                client = scope.get("client")
                wait = self.failures.fail(client[0] if client else "")
                if wait is not None:
                    replaced = True
                    await self._refuse(scope, receive, send, wait)
                    return
            if not replaced:
                await send(message)

        await self.app(scope, receive, send_or_refuse)

    async def _refuse(self, scope: Scope, receive: Receive, send: Send, wait: float) -> None:
        retry = max(1, math.ceil(wait))
        error = TooManyAuthFailures(
            f"more than {self.failures.max_failures} requests from this address failed their token check in "
            f"{self.failures.window_s:g} s; check the token (`ssts token list` shows which are revoked) and "
            f"retry after {retry} s",
            retry_after_s=retry,
        )
        response = problem_response(error)
        response.headers["Retry-After"] = str(retry)
        await response(scope, receive, send)

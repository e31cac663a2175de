"""Requests addressed to a host this server is not (the Host header) are refused.

Without `SSTS_PUBLIC_URL`, links are built from the address a request came to: an unchecked
Host header would let anyone who can reach the server have it hand out links to their own host.
Starlette's `TrustedHostMiddleware` decides which hosts pass (`SSTS_ALLOWED_HOSTS`); its
plain-text refusal is replaced by a problem, like every other error.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence

from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .errors import HostNotAllowed, problem_response

_TRUSTED = "ssts.trusted_host"


class AllowedHosts:
    def __init__(self, app: ASGIApp, allowed_hosts: Sequence[str], exempt_paths: Collection[str] = ()) -> None:
        self.app = app
        self.allowed_hosts = list(allowed_hosts)
        self.exempt_paths = exempt_paths
        self.allow_any = "*" in self.allowed_hosts
        # Used as the judge only: it calls `_mark` for a trusted host, and answers the others itself.
        self._judge = TrustedHostMiddleware(_mark, allowed_hosts=self.allowed_hosts, www_redirect=False)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if self.allow_any or scope["type"] != "http" or scope["path"] in self.exempt_paths:
            await self.app(scope, receive, send)
            return
        await self._judge(scope, receive, _discard)
        if scope.pop(_TRUSTED, False):
            await self.app(scope, receive, send)
            return
        host = next((value.decode("latin-1") for name, value in scope["headers"] if name == b"host"), "")
        error = HostNotAllowed(
            f"this server does not answer to the host {host[:100]!r}; address it by one of "
            f"{', '.join(self.allowed_hosts)}, or have the operator add the name to SSTS_ALLOWED_HOSTS"
        )
        await problem_response(error)(scope, receive, send)


async def _mark(scope: Scope, receive: Receive, send: Send) -> None:
    scope[_TRUSTED] = True


async def _discard(message: Message) -> None:
    pass

"""Headers that every answer carries, and the Content-Security-Policy of the documentation pages.

`nosniff` keeps a browser from reading a JSON answer or a stored file as HTML or script;
`no-referrer` keeps signed links (which hold their signature in the query) out of the Referer
header of whatever a page opens next. Answers other than the documentation pages get a policy
that lets them run nothing when opened as a page; the pages get one that lets them run only
their own files (served by the server: server/api_docs.py) and their inline start-up script.
"""

from __future__ import annotations

import base64
import hashlib
import re

from starlette.types import ASGIApp, Message, Receive, Scope, Send

SECURITY_HEADERS = {
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}
# An answer opened as a page runs nothing, loads nothing and cannot be framed.
API_POLICY = "default-src 'none'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.DOTALL)


def docs_policy(html: str) -> str:
    """The policy of a documentation page: its scripts are the server's files and the inline ones in
    `html` (by hash); styles may be inline (Swagger UI and ReDoc set them from script); images may be
    data: URIs (Swagger UI's icons); ReDoc's search runs in a worker made from a blob."""
    hashes = " ".join(
        f"'sha256-{base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()}'"
        for script in _INLINE_SCRIPT.findall(html)
    )
    return (
        f"default-src 'none'; script-src 'self' {hashes}; style-src 'self' 'unsafe-inline'; "
        "img-src 'self' data:; font-src 'self'; connect-src 'self'; worker-src 'self' blob:; "
        "frame-ancestors 'none'; base-uri 'none'; form-action 'none'"
    )


_RAW_HEADERS = [(name.lower().encode(), value.encode()) for name, value in SECURITY_HEADERS.items()]
_RAW_POLICY = (b"content-security-policy", API_POLICY.encode())


class SecurityHeaders:
    """Adds `SECURITY_HEADERS` to every answer, and `API_POLICY` to those without a policy of their own."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                # Raw header lists, not MutableHeaders: this runs on every answer, the exports' included.
                headers = list(message.get("headers", ()))
                headers += _RAW_HEADERS
                if not any(name.lower() == _RAW_POLICY[0] for name, _ in headers):
                    headers.append(_RAW_POLICY)
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)

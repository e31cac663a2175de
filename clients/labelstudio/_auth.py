"""Label Studio's API tokens, told apart by their form.

- A **Personal Access Token** (what a new organisation hands out; Account & Settings →
  Personal Access Token) is a JWT refresh token of djangorestframework-simplejwt
  (`label_studio/jwt_auth/`): three base64url parts, its payload's `token_type` `refresh`.
  It is not sent itself: `POST /api/token/refresh/ {"refresh": PAT}` answers
  `{"access": JWT}`, a short-lived access token (5 minutes) sent as `Authorization: Bearer`.
  Sent as `Token`, a PAT gets 401.
- A **legacy token** (40 hex digits; off by default in new organisations) is sent as
  `Authorization: Token <key>`.
- An access token given as is (`token_type` `access`) is sent as `Bearer` until it expires.
"""

from __future__ import annotations

import base64
import binascii
import json
import threading
import time
from collections.abc import Generator
from typing import Any, Literal

import httpx

from ._errors import LabelStudioError, error_text

REFRESH_PATH = "/api/token/refresh/"
# An access token this close to its `exp` is renewed before it is sent, not after a 401.
_EXPIRY_MARGIN_S = 30.0

TokenKind = Literal["pat", "access", "legacy"]


def jwt_claims(token: str) -> dict[str, Any] | None:
    """The payload of a JWT (not verified: only Label Studio can), or None if `token` is not one."""
    parts = token.split(".")
    if len(parts) != 3 or not all(parts):
        return None
    try:
        claims = json.loads(base64.urlsafe_b64decode(parts[1] + "=" * (-len(parts[1]) % 4)))
    except (ValueError, binascii.Error):
        return None
    return claims if isinstance(claims, dict) else None


def token_kind(token: str) -> TokenKind:
    """`pat` (a JWT refresh token), `access` (a JWT access token) or `legacy` (anything else)."""
    token_type = (jwt_claims(token) or {}).get("token_type")
    if token_type == "refresh":
        return "pat"
    if token_type == "access":
        return "access"
    return "legacy"


class LabelStudioAuth(httpx.Auth):
    """Signs each request as Label Studio wants for the token's kind; with a PAT it fetches an
    access token first, renews it when its `exp` is near, and once more on a 401. Thread-safe:
    concurrent requests share one access token and one renewal."""

    requires_response_body = True  # the refresh answer is read inside the flow

    def __init__(self, url: str, token: str) -> None:
        self.kind = token_kind(token)
        self._token = token
        self._refresh_url = url.rstrip("/") + REFRESH_PATH
        self._access: str | None = token if self.kind == "access" else None
        self._lock = threading.Lock()

    def auth_flow(self, request: httpx.Request) -> Generator[httpx.Request, httpx.Response, None]:
        if self.kind == "legacy":
            request.headers["Authorization"] = f"Token {self._token}"
            yield request
            return
        access = self._access
        if self.kind == "pat" and (access is None or _expires_soon(access)):
            access = yield from self._renew(access)
        request.headers["Authorization"] = f"Bearer {access}"
        response = yield request
        if response.status_code == 401 and self.kind == "pat":
            access = yield from self._renew(access)
            request.headers["Authorization"] = f"Bearer {access}"
            yield request

    def _renew(self, stale: str | None) -> Generator[httpx.Request, httpx.Response, str]:
        with self._lock:
            if self._access is not None and self._access != stale and not _expires_soon(self._access):
                return self._access  # another thread renewed it meanwhile
            response = yield httpx.Request("POST", self._refresh_url, json={"refresh": self._token})
            if response.is_error:
                raise LabelStudioError(
                    f"Label Studio refused the personal access token: POST {self._refresh_url} answered "
                    f"{response.status_code}: {error_text(response)}; make a new one (Account & Settings → "
                    "Personal Access Token) or give a legacy token",
                    status=response.status_code,
                    body=response.text,
                )
            try:
                access = str(response.json()["access"])
            except (ValueError, KeyError, TypeError) as exc:
                raise LabelStudioError(
                    f"Label Studio's answer to POST {self._refresh_url} holds no access token; is it Label Studio?"
                ) from exc
            self._access = access
            return access


def _expires_soon(access: str) -> bool:
    exp = (jwt_claims(access) or {}).get("exp")
    return isinstance(exp, int | float) and time.time() >= exp - _EXPIRY_MARGIN_S

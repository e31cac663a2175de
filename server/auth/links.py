"""Signed, expiring links: a frame or mask URL that a labelling tool can fetch without a token.

A link is the route's path with `expires` (Unix seconds) and `signature` added:
`/v1/surgeries/{id}/frames/{n}.jpg?expires=1767225600&signature=<urlsafe base64, no padding>`.
The signature is HMAC-SHA256, under the server's key, of the organisation that owns the
surgery, the path with its other query parameters, and the expiry. So a link opens exactly
that resource until it expires; another frame, another surgery, another organisation's data,
a later expiry or another route each need another signature, which only the server can make.

The key is `SSTS_URL_SIGNING_KEY`, or else a random key made once in
`$SSTS_DATA_DIR/url-signing.key` (mode 0600) and read from there afterwards. API processes
that do not share that folder must share `SSTS_URL_SIGNING_KEY`.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import hmac
import os
import secrets
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlencode

from ..config import Settings
from ..private_files import private_folder
from .errors import LinkExpired, LinkInvalid

KEY_FILE_NAME = "url-signing.key"
EXPIRES_PARAM = "expires"
SIGNATURE_PARAM = "signature"
LINK_PARAMS = frozenset({EXPIRES_PARAM, SIGNATURE_PARAM})
# Versioned, so that the signed message can change without old signatures matching new messages.
_MESSAGE_TAG = "ssts-link-v1"
# Expiries are rounded up to a step (at most an hour), so that links made within one step are
# equal and an export with links stays cacheable; a link lives between ttl and ttl + step.
_MAX_STEP_S = 3600


def canonical_resource(path: str, params: Iterable[tuple[str, str]] = ()) -> str:
    """The signed form of a request: its path, then its query parameters but the link's own, sorted."""
    kept = sorted((k, v) for k, v in params if k not in LINK_PARAMS)
    return path + ("?" + urlencode(kept) if kept else "")


@dataclass(frozen=True)
class LinkSigner:
    """Makes and checks signed links under one key."""

    key: bytes = field(repr=False)
    ttl_s: int = 7 * 24 * 3600

    def expiry(self, now: float | None = None) -> int:
        """The expiry of a link made at `now`: at least `ttl_s` later, rounded up to the step."""
        now = time.time() if now is None else now
        step = max(1, min(_MAX_STEP_S, self.ttl_s // 100))
        return -(-(int(now) + self.ttl_s) // step) * step

    def signature(self, organisation_id: int, resource: str, expires: int) -> str:
        message = f"{_MESSAGE_TAG}\n{organisation_id}\n{resource}\n{expires}".encode()
        digest = hmac.new(self.key, message, hashlib.sha256).digest()
        return base64.urlsafe_b64encode(digest).rstrip(b"=").decode("ascii")

    def sign(
        self, organisation_id: int, path: str, params: Mapping[str, str] | None = None, expires: int | None = None
    ) -> str:
        """The link to `path` (with its query `params`): the path and query, then `expires` and `signature`."""
        kept = sorted((params or {}).items())
        expires = self.expiry() if expires is None else expires
        signature = self.signature(organisation_id, canonical_resource(path, kept), expires)
        return path + "?" + urlencode([*kept, (EXPIRES_PARAM, str(expires)), (SIGNATURE_PARAM, signature)])

    def check(
        self, organisation_id: int, resource: str, expires: int, signature: str, now: float | None = None
    ) -> None:
        """Accept the link or raise.

        Raises:
            LinkInvalid: the signature is not this resource's and expiry's (checked first, in
                constant time, so that a forged link never reads as merely expired).
            LinkExpired: a genuine link past its expiry.
        """
        expected = self.signature(organisation_id, resource, expires)
        if not hmac.compare_digest(expected.encode("ascii"), signature.encode("utf-8", "replace")):
            raise invalid_link()
        now = time.time() if now is None else now
        if now >= expires:
            raise LinkExpired(
                f"this signed link expired at {time.strftime('%Y-%m-%d %H:%M:%S', time.gmtime(expires))} UTC; "
                "export again (GET .../masks?format=labelstudio) or ask POST .../link for a fresh link, "
                "or send a bearer token"
            )


def invalid_link() -> LinkInvalid:
    return LinkInvalid(
        "the link's signature does not match its path and expiry: use the link exactly as exported, "
        "or send `Authorization: Bearer <token>`"
    )


def signer_from_settings(settings: Settings) -> LinkSigner:
    """The signer of `settings`: SSTS_URL_SIGNING_KEY, else the data folder's key file (made if missing)."""
    if settings.url_signing_key is not None:
        key = settings.url_signing_key.get_secret_value().encode("utf-8")
    else:
        key = load_or_create_key(settings.data_dir / KEY_FILE_NAME)
    return LinkSigner(key=key, ttl_s=settings.signed_url_ttl_s)


def load_or_create_key(path: Path) -> bytes:
    """The key in `path`; a new random one written there (mode 0600) when there is none.

    Processes starting together agree on one key: the new key is written to a private temporary
    file and linked into place, which fails if another process linked its key first.
    """
    if not path.exists():
        private_folder(path.parent)
        temporary = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}")
        fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            with os.fdopen(fd, "w") as out:
                out.write(secrets.token_urlsafe(32) + "\n")
            with contextlib.suppress(FileExistsError):  # another process made it first: use theirs
                os.link(temporary, path)
        finally:
            temporary.unlink(missing_ok=True)
    key = path.read_text().strip()
    if len(key) < 32:
        raise ValueError(f"the URL signing key in {path} is shorter than 32 characters; delete it to make a new one")
    return key.encode("utf-8")


@dataclass(frozen=True)
class SignedLinks:
    """Links of one organisation that share one expiry (an export's): hashable, so a cache key."""

    signer: LinkSigner
    organisation_id: int
    expires: int

    def sign(self, path: str, params: Mapping[str, str] | None = None) -> str:
        return self.signer.sign(self.organisation_id, path, params, expires=self.expires)

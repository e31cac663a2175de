"""Tokens: made random, stored hashed, checked on every request, revoked by id."""

from __future__ import annotations

import datetime as dt
import hashlib
import secrets
import uuid
from collections.abc import Sequence
from dataclasses import dataclass

from sqlalchemy.orm import Session

from ..db.base import utcnow
from .errors import OrganisationNotFound, TokenInvalid, TokenNotFound
from .links import LinkSigner, invalid_link
from .models import ApiToken, Organisation
from .repository import AuthRepository

TOKEN_PREFIX = "ssts_"
NAME_MAX_CHARS = 200  # the organisations.name and api_tokens.name columns


@dataclass(frozen=True)
class NewToken:
    """A token just made: `secret` is the only copy of the token string."""

    token: ApiToken
    secret: str
    organisation_created: bool


def hash_token(secret: str) -> str:
    return hashlib.sha256(secret.encode("utf-8")).hexdigest()


def create_token(session: Session, organisation: str, name: str = "") -> NewToken:
    """A new token for `organisation`, which is created if it does not exist yet."""
    organisation = organisation.strip()
    if not 0 < len(organisation) <= NAME_MAX_CHARS or len(name) > NAME_MAX_CHARS:
        raise ValueError(f"organisation and token names are 1 to {NAME_MAX_CHARS} characters (a label may be empty)")
    repo = AuthRepository(session)
    org = repo.organisation_by_name(organisation)
    created = org is None
    if org is None:
        org = repo.add_organisation(organisation)
    # 32 random bytes: guessing is hopeless, so a fast hash (not a password hash) is enough.
    secret = TOKEN_PREFIX + secrets.token_urlsafe(32)
    token = repo.add_token(
        ApiToken(organisation=org, name=name, token_hash=hash_token(secret), prefix=secret[: len(TOKEN_PREFIX) + 6])
    )
    return NewToken(token=token, secret=secret, organisation_created=created)


def authenticate(session: Session, secret: str) -> Organisation:
    """The organisation a bearer token belongs to.

    Raises:
        TokenInvalid: unknown or revoked token.
    """
    token = AuthRepository(session).token_by_hash(hash_token(secret))
    if token is None:
        raise unknown_token()
    check_not_revoked(token.prefix, token.revoked_at)
    return token.organisation


def unknown_token() -> TokenInvalid:
    return TokenInvalid("the bearer token is not known; create one with `ssts token create --org NAME`")


def check_not_revoked(prefix: str, revoked_at: dt.datetime | None) -> None:
    """Raises TokenInvalid for a token revoked at `revoked_at` (None: not revoked)."""
    if revoked_at is not None:
        raise TokenInvalid(f"the bearer token {prefix}... was revoked on {revoked_at:%Y-%m-%d %H:%M} UTC; use another")


def authenticate_link(
    session: Session, signer: LinkSigner, surgery_id: uuid.UUID, resource: str, expires: int, signature: str
) -> Organisation:
    """The organisation whose signed link this is: the owner of the surgery, if it signed `resource`.

    Raises:
        LinkInvalid: a signature that is not the server's for this resource and expiry (also for a
            surgery that does not exist: a link says nothing about what exists).
        LinkExpired: a genuine link past its expiry.
    """
    organisation = AuthRepository(session).organisation_of_surgery(surgery_id)
    if organisation is None:
        raise invalid_link()
    signer.check(organisation.id, resource, expires, signature)
    return organisation


def list_tokens(session: Session, organisation: str | None = None) -> Sequence[ApiToken]:
    repo = AuthRepository(session)
    if organisation is not None and repo.organisation_by_name(organisation) is None:
        raise OrganisationNotFound(f"no organisation named {organisation!r}")
    return repo.tokens(organisation)


def revoke_token(session: Session, token_id: int) -> ApiToken:
    """Revoke a token (it stays listed, marked revoked); revoking twice keeps the first date."""
    token = AuthRepository(session).token(token_id)
    if token is None:
        raise TokenNotFound(f"no token with id {token_id}; `ssts token list` shows the ids")
    if token.revoked_at is None:
        token.revoked_at = utcnow()
        session.flush()
    return token

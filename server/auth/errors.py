"""What authentication refuses."""

from typing import ClassVar

from ..errors import Forbidden, NotFound, TooManyRequests, Unauthorized

# The challenge of the Label Studio ML backend routes: Label Studio sends HTTP Basic credentials.
BASIC_CHALLENGE = 'Basic realm="ssts-labelstudio", charset="UTF-8"'


class TokenMissing(Unauthorized):
    """No `Authorization: Bearer <token>` header."""

    slug = "token-missing"
    title = "API token missing"


class TokenInvalid(Unauthorized):
    """The token is unknown or revoked."""

    slug = "token-invalid"
    title = "API token invalid"


class BasicTokenMissing(TokenMissing):
    """No credentials on a Label Studio ML backend route: Basic auth, the token as password."""

    headers: ClassVar[dict[str, str]] = {"WWW-Authenticate": BASIC_CHALLENGE}


class BasicTokenInvalid(TokenInvalid):
    """The Basic-auth password (or bearer token) is not a valid token."""

    headers: ClassVar[dict[str, str]] = {"WWW-Authenticate": BASIC_CHALLENGE}


class LinkInvalid(Forbidden):
    """The signature of a signed link does not match its path and expiry (altered, or for another path)."""

    slug = "link-invalid"
    title = "Signed link invalid"


class LinkExpired(Forbidden):
    """The signed link is past its expiry: export again for fresh links."""

    slug = "link-expired"
    title = "Signed link expired"


class TokenNotFound(NotFound):
    slug = "token-not-found"
    title = "No such token"


class OrganisationNotFound(NotFound):
    slug = "organisation-not-found"
    title = "No such organisation"


class TooManyAuthFailures(TooManyRequests):
    """Too many requests from this address failed their token check; `Retry-After` says when to retry."""

    slug = "too-many-auth-failures"
    title = "Too many failed authentications"

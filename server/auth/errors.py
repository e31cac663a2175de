"""What authentication refuses."""

from ..errors import NotFound, Unauthorized


class TokenMissing(Unauthorized):
    """No `Authorization: Bearer <token>` header."""

    slug = "token-missing"
    title = "API token missing"


class TokenInvalid(Unauthorized):
    """The token is unknown or revoked."""

    slug = "token-invalid"
    title = "API token invalid"


class TokenNotFound(NotFound):
    slug = "token-not-found"
    title = "No such token"


class OrganisationNotFound(NotFound):
    slug = "organisation-not-found"
    title = "No such organisation"

"""Who is calling: `CurrentOrg` (a bearer token), `FrameReader` (a bearer token or a signed link),
`LabelStudioOrg` (Label Studio's HTTP Basic credentials, the token as password)."""

from __future__ import annotations

import base64
import binascii
import uuid
from typing import Annotated

from fastapi import Depends, Query, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBasic, HTTPBearer
from sqlalchemy.orm import Session

from ..db.engine import commit
from ..deps import RuntimeDep, SessionDep
from .errors import BasicTokenInvalid, BasicTokenMissing, TokenInvalid, TokenMissing
from .links import canonical_resource, invalid_link
from .models import Organisation
from .service import authenticate, authenticate_link

# auto_error=False: a missing header is our own problem+json 401, not FastAPI's 403.
_bearer = HTTPBearer(auto_error=False, description="An API token from `ssts token create --org NAME`.")


def current_organisation(
    session: SessionDep, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> Organisation:
    if credentials is None or not credentials.credentials:
        raise TokenMissing("send the header `Authorization: Bearer <token>`; create a token with `ssts token create`")
    return _read(session, authenticate(session, credentials.credentials))


CurrentOrg = Annotated[Organisation, Depends(current_organisation)]


async def bearer_token(credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> str:
    """The bearer token, not yet checked: for a route that checks it in its own session
    (`authenticate`), in the one thread-pool hop it makes."""
    if credentials is None or not credentials.credentials:
        raise TokenMissing("send the header `Authorization: Bearer <token>`; create a token with `ssts token create`")
    return credentials.credentials


BearerToken = Annotated[str, Depends(bearer_token)]


def frame_reader(
    request: Request,
    session: SessionDep,
    runtime: RuntimeDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    expires: Annotated[
        int | None, Query(description="Signed link: its expiry (Unix seconds). Instead of a bearer token.")
    ] = None,
    signature: Annotated[
        str | None, Query(description="Signed link: HMAC-SHA256 of the path and expiry (urlsafe base64).")
    ] = None,
) -> Organisation:
    """The organisation of the bearer token or, without one, of a valid signed link to this very URL."""
    if credentials is not None and credentials.credentials:
        return _read(session, authenticate(session, credentials.credentials))
    if expires is None and signature is None:
        raise TokenMissing(
            "send the header `Authorization: Bearer <token>` (create a token with `ssts token create`), "
            "or use a signed link from a labelstudio export"
        )
    if expires is None or signature is None:
        raise invalid_link()
    surgery = request.path_params.get("surgery_id", "")
    try:
        surgery_id = uuid.UUID(surgery)
    except ValueError as exc:
        raise invalid_link() from exc
    # The route's own path, not the URL's: the same under a proxy's root path.
    path = request.scope["route"].path_format.format(**request.path_params)
    resource = canonical_resource(path, request.query_params.multi_items())
    return _read(session, authenticate_link(session, runtime.link_signer(), surgery_id, resource, expires, signature))


# A frame or mask route: a bearer token, or a signed link (`?expires=...&signature=...`).
FrameReader = Annotated[Organisation, Depends(frame_reader)]


def _read(session: Session, organisation: Organisation) -> Organisation:
    """The organisation, its read transaction ended: no connection is held into the next hop (server/routing.py)."""
    commit(session)
    return organisation


class _LabelStudioAuth(HTTPBasic):
    """HTTP Basic credentials whose password is an API token (Label Studio sends Basic auth only).

    Also accepted: the token as user name with an empty password (`curl -u TOKEN:`), and a bearer
    token (scripts). Returns the token, or None when the request has no credentials.
    """

    async def __call__(self, request: Request) -> str | None:  # type: ignore[override]
        scheme, _, param = request.headers.get("Authorization", "").partition(" ")
        if scheme.lower() == "bearer":
            return param.strip() or None
        if scheme.lower() != "basic" or not param.strip():
            return None
        try:
            user, colon, password = base64.b64decode(param.strip(), validate=True).decode("utf-8").partition(":")
        except (binascii.Error, UnicodeDecodeError) as exc:
            raise BasicTokenInvalid("the Basic credentials are not base64 of `user:password`") from exc
        if not colon:
            raise BasicTokenInvalid("the Basic credentials are not base64 of `user:password`")
        return password or user or None


_labelstudio_auth = _LabelStudioAuth(
    auto_error=False,
    scheme_name="LabelStudioBasic",
    realm="ssts-labelstudio",
    description="HTTP Basic: any user name, an API token (`ssts token create`) as password.",
)


def labelstudio_organisation(
    session: SessionDep, token: Annotated[str | None, Depends(_labelstudio_auth)]
) -> Organisation:
    if token is None:
        raise BasicTokenMissing(
            "send HTTP Basic credentials with an API token as password: in Label Studio, the model "
            "connection's Basic Authentication (any user name, the token from `ssts token create` as password)"
        )
    try:
        return _read(session, authenticate(session, token))
    except TokenInvalid as exc:
        raise BasicTokenInvalid(exc.detail) from exc


LabelStudioOrg = Annotated[Organisation, Depends(labelstudio_organisation)]

"""The `CurrentOrg` dependency: the organisation of the request's bearer token."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from ..deps import SessionDep
from .errors import TokenMissing
from .models import Organisation
from .service import authenticate

# auto_error=False: a missing header is our own problem+json 401, not FastAPI's 403.
_bearer = HTTPBearer(auto_error=False, description="An API token from `ssts token create --org NAME`.")


def current_organisation(
    session: SessionDep, credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)]
) -> Organisation:
    if credentials is None or not credentials.credentials:
        raise TokenMissing("send the header `Authorization: Bearer <token>`; create a token with `ssts token create`")
    return authenticate(session, credentials.credentials)


CurrentOrg = Annotated[Organisation, Depends(current_organisation)]

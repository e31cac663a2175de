"""What the routes under `/v1/surgeries/{surgery_id}` share: the path's surgery, and the
problems every such route can answer."""

from __future__ import annotations

import uuid
from typing import Annotated, Any

from fastapi import Depends

from ..auth.deps import CurrentOrg
from ..auth.errors import TokenInvalid, TokenMissing
from ..deps import SessionDep
from ..errors import InvalidRequest, ProblemError, problem_responses
from .errors import SurgeryNotFound
from .models import Surgery
from .service import get_surgery


def current_surgery(surgery_id: uuid.UUID, org: CurrentOrg, session: SessionDep) -> Surgery:
    """The path's surgery, if it is the token's organisation's (`SurgeryNotFound` otherwise)."""
    return get_surgery(session, org, surgery_id)


CurrentSurgery = Annotated[Surgery, Depends(current_surgery)]


def surgery_problems(*errors: type[ProblemError]) -> dict[int | str, dict[str, Any]]:
    """The OpenAPI responses of a route under a surgery: the token's, the request's, the
    surgery's, and the route's own `errors`."""
    return problem_responses(TokenMissing, TokenInvalid, InvalidRequest, SurgeryNotFound, *errors)

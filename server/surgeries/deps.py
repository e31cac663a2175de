"""What the routes under `/v1/surgeries/{surgery_id}` share: the path's surgery, and the
problems every such route can answer."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from typing import Annotated, Any

from fastapi import Depends, Path
from sqlalchemy.orm import Session

from ..auth.deps import CurrentOrg
from ..auth.errors import TokenInvalid, TokenMissing
from ..db.engine import commit
from ..db.versioned import VersionedResults
from ..deps import SessionDep
from ..errors import InvalidRequest, ProblemError, problem_responses
from .errors import SurgeryNotFound
from .models import Surgery
from .service import get_surgery


def current_surgery(surgery_id: uuid.UUID, org: CurrentOrg, session: SessionDep) -> Surgery:
    """The path's surgery, if it is the token's organisation's (`SurgeryNotFound` otherwise)."""
    surgery = get_surgery(session, org, surgery_id)
    commit(session)  # no connection held into the next hop (server/routing.py)
    return surgery


CurrentSurgery = Annotated[Surgery, Depends(current_surgery)]

def path_result(repository: Callable[[Session], VersionedResults[Any]], parameter: str) -> Any:
    """A dependency for the path's result (a calibration, model, segmentation) of the path's
    surgery, its id in the path as `parameter`; the repository's not-found problem otherwise."""

    def result(surgery: CurrentSurgery, session: SessionDep, result_id: uuid.UUID) -> Any:
        found = repository(session).require(surgery.id, result_id)
        commit(session)  # no connection held into the next hop (server/routing.py)
        return found

    # The path parameter's name is this call's: an annotation object, not the postponed string,
    # which FastAPI would evaluate without this scope.
    result.__annotations__["result_id"] = Annotated[uuid.UUID, Path(alias=parameter)]

    return Depends(result)


def surgery_problems(*errors: type[ProblemError]) -> dict[int | str, dict[str, Any]]:
    """The OpenAPI responses of a route under a surgery: the token's, the request's, the
    surgery's, and the route's own `errors`."""
    return problem_responses(TokenMissing, TokenInvalid, InvalidRequest, SurgeryNotFound, *errors)

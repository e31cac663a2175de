"""`/v1/surgeries/{id}/jobs` and `/v1/jobs/{id}`: queue, read, list and cancel jobs."""

from __future__ import annotations

import uuid
from typing import Annotated, Any

from fastapi import APIRouter, Query, status

from ..auth.deps import CurrentOrg
from ..auth.errors import TokenInvalid, TokenMissing
from ..calibrations.errors import CalibrationNotFound
from ..deps import MAX_OFFSET, RuntimeDep, SessionDep
from ..errors import InvalidRequest, PayloadTooLarge, ProblemError, RequestBodyTimeout, problem_responses
from ..routing import CommittingRoute
from ..surgeries.errors import SurgeryNotFound
from ..trained_models.errors import ModelNotFound
from . import service
from .errors import JobAlreadyFinished, JobInputMissing, JobNotFound, JobParamsInvalid
from .schemas import JobCreate, JobOut, JobPage

router = APIRouter(route_class=CommittingRoute, tags=["jobs"])


def _errors(*errors: type[ProblemError]) -> dict[int | str, dict[str, Any]]:
    return problem_responses(TokenMissing, TokenInvalid, InvalidRequest, *errors)


@router.post(
    "/v1/surgeries/{surgery_id}/jobs",
    status_code=status.HTTP_202_ACCEPTED,
    summary="Queue a calibrate, train, segment or pipeline job",
    description=(
        "Params mirror the CLI (docs/api.md). A job whose input is missing is refused with 409 naming what to "
        "run first. The job is queued once it is stored; poll GET /v1/jobs/{id}."
    ),
    responses=_errors(
        SurgeryNotFound, JobParamsInvalid, JobInputMissing, CalibrationNotFound, ModelNotFound, PayloadTooLarge,
        RequestBodyTimeout,
    ),
)
def create_job(
    surgery_id: uuid.UUID, body: JobCreate, org: CurrentOrg, session: SessionDep, runtime: RuntimeDep
) -> JobOut:
    job = service.create_job(
        session, runtime.queue, org, surgery_id, body.kind, body.params, runtime.settings.job_max_attempts
    )
    return JobOut.of(job)


@router.get(
    "/v1/surgeries/{surgery_id}/jobs",
    summary="The surgery's jobs, newest first",
    responses=_errors(SurgeryNotFound),
)
def list_jobs(
    surgery_id: uuid.UUID,
    org: CurrentOrg,
    session: SessionDep,
    limit: Annotated[int, Query(ge=1, le=100)] = 20,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
) -> JobPage:
    items, total = service.list_jobs(session, org, surgery_id, limit, offset)
    return JobPage(items=[JobOut.of(j) for j in items], total=total, limit=limit, offset=offset)


@router.get(
    "/v1/jobs/{job_id}", summary="A job: status, progress, phase, error, result", responses=_errors(JobNotFound)
)
def get_job(job_id: uuid.UUID, org: CurrentOrg, session: SessionDep) -> JobOut:
    return JobOut.of(service.get_job(session, org, job_id))


@router.post(
    "/v1/jobs/{job_id}/cancel",
    summary="Cancel a job",
    description="A queued job never starts; a running one stops at its next progress step (status stays "
    "`running` with `cancel_requested` until then).",
    responses=_errors(JobNotFound, JobAlreadyFinished),
)
def cancel_job(job_id: uuid.UUID, org: CurrentOrg, session: SessionDep) -> JobOut:
    return JobOut.of(service.cancel_job(session, org, job_id))

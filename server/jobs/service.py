"""The rules of jobs: queueing one (after its kind's checks, `kinds/`), cancelling, reading.

A job is created in the request's transaction and enqueued only once that transaction has
committed (`on_commit`), so a worker never receives an id it cannot read.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Sequence

from sqlalchemy.orm import Session

from ..auth.models import Organisation
from ..db.base import utcnow
from ..db.engine import on_commit
from ..surgeries.models import Surgery
from ..surgeries.service import get_surgery
from .errors import (
    JobAlreadyFinished,
    JobNotFound,
)
from .kinds import KINDS
from .models import Job
from .queue import JobQueue
from .repository import JobRepository

log = logging.getLogger("ssts.jobs")


def create_job(
    session: Session,
    queue: JobQueue,
    organisation: Organisation,
    surgery_id: uuid.UUID,
    kind: str,
    raw_params: dict[str, object],
    max_attempts: int,
) -> Job:
    """Queue a job of `kind` on the surgery.

    Raises:
        SurgeryNotFound: not the organisation's surgery.
        JobParamsInvalid: bad params (or frames outside the video).
        JobInputMissing: what the job needs is not there yet; the detail says what to run first.
        CalibrationNotFound, ModelNotFound: a `calibration_id` / `model_id` not of this surgery.
    """
    return create_job_for_surgery(
        session, queue, get_surgery(session, organisation, surgery_id), kind, raw_params, max_attempts
    )


def create_job_for_surgery(
    session: Session,
    queue: JobQueue,
    surgery: Surgery,
    kind: str,
    raw_params: dict[str, object],
    max_attempts: int,
) -> Job:
    """`create_job` on a surgery already read (and checked to be the caller's)."""
    job_kind = KINDS[kind]
    params = job_kind.parse(dict(raw_params))
    job_kind.check(session, surgery, params)
    job = JobRepository(session).add(
        Job(
            surgery_id=surgery.id,
            kind=kind,
            params=params.model_dump(mode="json"),
            status="queued",
            message="queued",
            max_attempts=max_attempts,
        )
    )
    job_id = job.id
    on_commit(session, lambda: enqueue(queue, job_id))
    return job


def enqueue(queue: JobQueue, job_id: uuid.UUID) -> None:
    try:
        queue.enqueue(job_id)
    except Exception:
        # The row is committed: a worker's reaper re-enqueues a queued job nobody picked up.
        log.exception("could not enqueue job %s; the reaper will enqueue it again", job_id)


def get_job(session: Session, organisation: Organisation, job_id: uuid.UUID) -> Job:
    job = JobRepository(session).get_for_org(organisation.id, job_id)
    if job is None:
        raise JobNotFound(f"no job {job_id} in organisation {organisation.name!r}")
    return job


def list_jobs(
    session: Session, organisation: Organisation, surgery_id: uuid.UUID, limit: int, offset: int
) -> tuple[Sequence[Job], int]:
    surgery = get_surgery(session, organisation, surgery_id)
    repo = JobRepository(session)
    return repo.page(surgery.id, limit, offset), repo.count(surgery.id)


def cancel_job(session: Session, organisation: Organisation, job_id: uuid.UUID) -> Job:
    """A queued job is cancelled at once (it never starts); a running one stops at its next progress step.

    Raises:
        JobNotFound, JobAlreadyFinished.
    """
    job = get_job(session, organisation, job_id)
    repo = JobRepository(session)
    now = utcnow()
    cancelled = repo.update_if(
        job.id,
        Job.status == "queued",
        status="cancelled",
        cancel_requested=True,
        finished_at=now,
        message="cancelled before it started",
    )
    if not cancelled and not repo.update_if(
        job.id, Job.status == "running", cancel_requested=True, message="cancel requested"
    ):
        session.refresh(job)
        raise JobAlreadyFinished(f"job {job.id} has already {job.status}; there is nothing to cancel")
    session.refresh(job)
    return job

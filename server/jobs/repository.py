"""SQL for jobs: reads within one organisation, and the atomic state changes workers make.

A state change is one conditional UPDATE (`... WHERE status = 'queued'`), so that two
workers given the same job id (a re-delivery, a requeue) cannot both run it.
"""

from __future__ import annotations

import datetime as dt
import uuid
from collections.abc import Sequence
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from ..db.base import utcnow
from ..surgeries.models import Surgery
from .models import Job


class JobRepository:
    def __init__(self, session: Session) -> None:
        self.session = session

    def add(self, job: Job) -> Job:
        self.session.add(job)
        self.session.flush()
        return job

    def get_for_org(self, organisation_id: int, job_id: uuid.UUID) -> Job | None:
        return self.session.scalar(
            select(Job).join(Surgery).where(Job.id == job_id, Surgery.organisation_id == organisation_id)
        )

    def get(self, job_id: uuid.UUID) -> Job | None:
        return self.session.get(Job, job_id, populate_existing=True)

    def page(self, surgery_id: uuid.UUID, limit: int, offset: int) -> Sequence[Job]:
        return self.session.scalars(
            select(Job)
            .where(Job.surgery_id == surgery_id)
            .order_by(Job.created_at.desc(), Job.id)
            .limit(limit)
            .offset(offset)
        ).all()

    def queued_of_kind(self, surgery_id: uuid.UUID, kind: str) -> Job | None:
        """A job of `kind` on the surgery that is queued and not started, if there is one."""
        return self.session.scalar(
            select(Job).where(Job.surgery_id == surgery_id, Job.kind == kind, Job.status == "queued").limit(1)
        )

    def count(self, surgery_id: uuid.UUID) -> int:
        return self.session.scalar(select(func.count()).select_from(Job).where(Job.surgery_id == surgery_id)) or 0

    def update_if(self, job_id: uuid.UUID, *conditions: Any, **values: Any) -> bool:
        values.setdefault("updated_at", utcnow())
        statement = update(Job).where(Job.id == job_id, *conditions).values(**values)
        result = self.session.execute(statement.execution_options(synchronize_session=False))
        return bool(result.rowcount)  # type: ignore[attr-defined]

    def claim(self, job_id: uuid.UUID, worker_id: str, lease_s: float) -> bool:
        """Mark the queued job running for `worker_id`; False if it is not queued (taken, done, cancelled)."""
        now = utcnow()
        return self.update_if(
            job_id,
            Job.status == "queued",
            status="running",
            worker_id=worker_id,
            attempts=Job.attempts + 1,
            started_at=now,
            heartbeat_at=now,
            lease_expires_at=now + dt.timedelta(seconds=lease_s),
            progress=0.0,
            message="started",
        )

    def heartbeat(
        self, job_id: uuid.UUID, worker_id: str, lease_s: float, **values: Any
    ) -> bool:
        """Extend the lease of a job this worker runs (and write `values`, e.g. progress); False if it lost it."""
        now = utcnow()
        return self.update_if(
            job_id,
            Job.status == "running",
            Job.worker_id == worker_id,
            heartbeat_at=now,
            lease_expires_at=now + dt.timedelta(seconds=lease_s),
            **values,
        )

    def cancel_requested(self, job_id: uuid.UUID) -> bool:
        return bool(self.session.scalar(select(Job.cancel_requested).where(Job.id == job_id)))

    def finish(self, job_id: uuid.UUID, worker_id: str, status: str, **values: Any) -> bool:
        """End a job this worker runs: succeeded, failed or cancelled."""
        return self.update_if(
            job_id,
            Job.status == "running",
            Job.worker_id == worker_id,
            status=status,
            finished_at=utcnow(),
            lease_expires_at=None,
            **values,
        )

    def requeue(self, job_id: uuid.UUID, *conditions: Any, **values: Any) -> bool:
        return self.update_if(
            job_id, *conditions, status="queued", worker_id=None, lease_expires_at=None, **values
        )

    def expired(self, now: dt.datetime) -> Sequence[Job]:
        """Running jobs whose lease ran out: their worker died or hangs."""
        return self.session.scalars(
            select(Job).where(Job.status == "running", Job.lease_expires_at < now).order_by(Job.created_at)
        ).all()

    def stale_queued(self, before: dt.datetime) -> Sequence[Job]:
        """Jobs queued and untouched since `before` (their queue message may be lost)."""
        return self.session.scalars(
            select(Job).where(Job.status == "queued", Job.updated_at < before).order_by(Job.created_at)
        ).all()

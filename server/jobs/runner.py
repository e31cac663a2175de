"""Running one job: claim it, heartbeat while it runs, report progress, finish or give it back.

`execute(runtime, job_id)` is what a worker does with a job id from the queue. `reap(runtime)`
is what every worker process does periodically: a running job whose lease ran out (its
worker died) is queued again, or failed once it has used its attempts.

A failed job's `error` is for its user: the engine's refusal (an `SstsError`) as it was said,
without the server's file paths, or, for anything unexpected, a message that names the job and
what to do. The traceback goes to the log (`ssts.jobs`) with the job id, never to the client.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import logging
import os
import re
import socket
import threading
import time
import uuid
from collections.abc import Iterator
from typing import Any

from sqlalchemy.orm import Session

from ssts_engine import SstsError

from ..db.base import utcnow
from ..db.engine import transaction
from ..errors import ProblemError
from ..runtime import Runtime
from .kinds import KINDS
from .models import Job
from .phases import PhaseContext
from .repository import JobRepository

log = logging.getLogger("ssts.jobs")

ERROR_CHARS = 2000
# An absolute file path (two levels at least) as the engine writes it into a message: the
# server's own layout, which means nothing to the client (API paths, /v1/..., are kept).
_SERVER_PATH = re.compile(r"(?<![\w/.~-])/(?!v1/)[\w.+@~-]+(?:/[\w.+@~-]*)+")
# Queued jobs untouched for this many leases are enqueued again (their message may be lost).
STALE_QUEUED_LEASES = 5


class Cancelled(Exception):
    """The job's cancel was requested: it stops at this progress step."""


class LostJob(Exception):
    """The job is no longer this worker's (its lease ran out and it was given to another)."""


def worker_id() -> str:
    return f"{socket.gethostname()}:{os.getpid()}:{threading.get_ident()}"


class _Run:
    """One run of a job by this worker: progress throttling, heartbeats, the cancel flag."""

    def __init__(self, runtime: Runtime, job: Job, me: str) -> None:
        self.runtime = runtime
        self.job_id = job.id
        self.me = me
        self.phases = tuple(phase.name for phase in KINDS[job.kind].phases)
        self.phase_index = 0
        self.result: dict[str, Any] = dict(job.result or {})
        settings = runtime.settings
        self.lease_s = settings.job_lease_s
        self.interval_s = settings.job_progress_interval_s
        self.cancel = threading.Event()
        self.lost = threading.Event()
        self._stop = threading.Event()
        self._last_write = 0.0
        self._reached = 0.0
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._beat, name=f"heartbeat-{job.id}", daemon=True)

    def __enter__(self) -> _Run:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _write(self, **values: Any) -> None:
        with self._lock, transaction(self.runtime.sessions) as session:
            repo = JobRepository(session)
            if not repo.heartbeat(self.job_id, self.me, self.lease_s, **values):
                self.lost.set()
                return
            if repo.cancel_requested(self.job_id):
                self.cancel.set()

    def _beat(self) -> None:
        while not self._stop.wait(self.runtime.settings.job_heartbeat_s):
            try:
                self._write()
            except Exception:
                log.warning("heartbeat of job %s failed; retrying", self.job_id, exc_info=True)

    def begin_phase(self, index: int) -> None:
        self.phase_index = index
        self._write(phase=self.phases[index], progress=self._overall(0.0), result=self.result or None)
        self._last_write = time.monotonic()
        self.check()

    def check(self) -> None:
        if self.lost.is_set():
            raise LostJob(f"job {self.job_id} was given to another worker")
        if self.cancel.is_set():
            raise Cancelled()

    def _overall(self, fraction: float) -> float:
        # Never backwards: the robust calibration's stages each count from 0 (docs/api.md).
        overall = min(1.0, max(0.0, (self.phase_index + fraction) / len(self.phases)))
        self._reached = max(self._reached, overall)
        return self._reached

    def progress(self, fraction: float, message: str) -> None:
        """The engine's progress callback: a throttled write, then the cancel check."""
        now = time.monotonic()
        if now - self._last_write >= self.interval_s:
            self._last_write = now
            self._write(progress=self._overall(fraction), message=message[:500])
        self.check()

    @contextlib.contextmanager
    def read(self) -> Iterator[Session]:
        with transaction(self.runtime.sessions) as session:
            yield session

    @contextlib.contextmanager
    def save(self) -> Iterator[Session]:
        """A transaction that commits only while the job is still this worker's."""
        with transaction(self.runtime.sessions) as session:
            if not JobRepository(session).heartbeat(self.job_id, self.me, self.lease_s):
                raise LostJob(f"job {self.job_id} was given to another worker")
            yield session

    def context(self, surgery_id: uuid.UUID) -> PhaseContext:
        settings = self.runtime.settings
        return PhaseContext(
            job_id=self.job_id,
            surgery_id=surgery_id,
            storage=self.runtime.storage,
            read=self.read,
            save=self.save,
            progress=self.progress,
            device=settings.device,
            calibration_workers=settings.calibration_workers,
        )


def execute(runtime: Runtime, job_id: uuid.UUID) -> None:
    """Run the job if it is queued (else do nothing: a re-delivered or cancelled id)."""
    me = worker_id()
    with transaction(runtime.sessions) as session:
        repo = JobRepository(session)
        if not repo.claim(job_id, me, runtime.settings.job_lease_s):
            log.info("job %s is not queued; skipped", job_id)
            return
        job = repo.get(job_id)
        assert job is not None
    log.info("job %s (%s) started, attempt %d of %d", job.id, job.kind, job.attempts, job.max_attempts)
    with _Run(runtime, job, me) as run:
        try:
            _run_phases(run, job)
        except Cancelled:
            _finish(runtime, job, me, "cancelled", message="cancelled", result=run.result or None)
        except LostJob:
            log.warning("job %s: lost its lease to another worker; this run's work is dropped", job.id)
        except (SstsError, ProblemError) as exc:
            # A refusal of the engine (bad input, a frame not covered, ...): running it again gives the same.
            _fail(runtime, job, me, exc, run.result)
        except Exception as exc:
            if job.attempts < job.max_attempts:
                _retry(runtime, job, me, exc)
            else:
                _fail(runtime, job, me, exc, run.result)
        else:
            _finish(runtime, job, me, "succeeded", progress=1.0, message="done", result=run.result,
                    error=None, error_traceback=None)


def _run_phases(run: _Run, job: Job) -> None:
    kind = KINDS[job.kind]
    params = kind.parse(job.params)
    ctx = run.context(job.surgery_id)
    for index, phase in enumerate(kind.phases):
        run.begin_phase(index)
        phase.run(ctx, params, run.result)


def _finish(runtime: Runtime, job: Job, me: str, status: str, **values: Any) -> None:
    with transaction(runtime.sessions) as session:
        if JobRepository(session).finish(job.id, me, status, **values):
            log.info("job %s %s", job.id, status)


def client_error(job_id: uuid.UUID, exc: BaseException) -> str:
    """What the job's user is told of `exc`: an engine refusal's own words (file paths removed),
    else that something unexpected happened, with the job id to report."""
    if isinstance(exc, SstsError | ProblemError):
        message = _SERVER_PATH.sub("(a file on the server)", str(exc)).strip()
        if message:
            return message[:ERROR_CHARS]
    return (
        f"job {job_id} stopped on an unexpected error in the server, not on its input; run the job again "
        f"(POST it anew), and if it fails again, give the operator the job id {job_id}: the server's log "
        "has the details under it"
    )


def _fail(runtime: Runtime, job: Job, me: str, exc: BaseException, result: dict[str, Any]) -> None:
    message = client_error(job.id, exc)
    log.error("job %s failed (attempt %d of %d): %s", job.id, job.attempts, job.max_attempts, message, exc_info=exc)
    _finish(runtime, job, me, "failed", error=message, error_traceback=None, message="failed", result=result or None)


def _retry(runtime: Runtime, job: Job, me: str, exc: BaseException) -> None:
    message = client_error(job.id, exc)
    log.warning("job %s: attempt %d of %d failed; queued again", job.id, job.attempts, job.max_attempts,
                exc_info=exc)
    with transaction(runtime.sessions) as session:
        repo = JobRepository(session)
        requeued = repo.requeue(
            job.id, Job.status == "running", Job.worker_id == me,
            error=message, error_traceback=None, message=f"attempt {job.attempts} failed; queued again",
        )
    if requeued:
        runtime.queue.enqueue(job.id)


def reap(runtime: Runtime) -> list[uuid.UUID]:
    """Queue again the running jobs whose lease ran out (fail those out of attempts), and enqueue
    again the queued jobs nobody has picked up for long; returns the ids enqueued."""
    now = utcnow()
    lease = runtime.settings.job_lease_s
    enqueue: list[uuid.UUID] = []
    with transaction(runtime.sessions) as session:
        repo = JobRepository(session)
        for job in repo.expired(now):
            still_expired = (Job.status == "running", Job.lease_expires_at < now)
            died = (
                f"the worker running it ({job.worker_id}) sent no heartbeat for {lease:g} s "
                f"(attempt {job.attempts} of {job.max_attempts})"
            )
            if job.cancel_requested:
                if repo.update_if(job.id, *still_expired, status="cancelled", finished_at=now, lease_expires_at=None,
                                  message=f"cancelled ({died})"):
                    log.info("job %s cancelled: its worker died before it stopped", job.id)
            elif job.attempts >= job.max_attempts:
                error = job.error or f"{died}; no attempt is left"
                if repo.update_if(job.id, *still_expired, status="failed", finished_at=now, lease_expires_at=None,
                                  error=error, error_traceback=None, message="failed"):
                    log.error("job %s failed: %s", job.id, died)
            elif repo.requeue(job.id, *still_expired, message=f"{died}; queued again"):
                log.warning("job %s: %s; queued again", job.id, died)
                enqueue.append(job.id)
        for job in repo.stale_queued(now - dt.timedelta(seconds=STALE_QUEUED_LEASES * lease)):
            if repo.update_if(job.id, Job.status == "queued", updated_at=now):
                enqueue.append(job.id)
    for job_id in enqueue:
        runtime.queue.enqueue(job_id)
    return enqueue

"""The reaper: a running job whose lease ran out is queued again, or failed once out of attempts.

The dead worker is the state it leaves in the jobs table (running, lease in the past); the
reaper is `server.jobs.runner.reap`, which every worker process runs periodically.
"""

from __future__ import annotations

import datetime as dt
import uuid

from sqlalchemy import update

from server.db.base import utcnow
from server.db.engine import transaction
from server.jobs.models import Job
from server.jobs.runner import reap
from server.runtime import Runtime

from ..testclient import TestClient

Headers = dict[str, str]


def _queued_job(client: TestClient, auth: Headers, surgery_id: str) -> uuid.UUID:
    response = client.post(f"/v1/surgeries/{surgery_id}/jobs", json={"kind": "calibrate"}, headers=auth)
    assert response.status_code == 202, response.text
    return uuid.UUID(response.json()["id"])


def _dead_worker(runtime: Runtime, job_id: uuid.UUID, attempts: int, error: str | None = None) -> None:
    past = utcnow() - dt.timedelta(seconds=60)
    with transaction(runtime.sessions) as session:
        session.execute(
            update(Job)
            .where(Job.id == job_id)
            .values(status="running", attempts=attempts, worker_id="gone:1:1", lease_expires_at=past, error=error)
        )


def test_an_expired_job_is_queued_again(client: TestClient, auth: Headers, uploaded: str, runtime: Runtime) -> None:
    job_id = _queued_job(client, auth, uploaded)
    _dead_worker(runtime, job_id, attempts=1)
    before = runtime.queue.pending()
    assert reap(runtime) == [job_id]
    assert runtime.queue.pending() == before + 1
    job = client.get(f"/v1/jobs/{job_id}", headers=auth).json()
    assert job["status"] == "queued" and job["worker"] is None and job["attempts"] == 1
    assert "sent no heartbeat" in job["message"]
    assert reap(runtime) == []  # once


def test_an_expired_job_out_of_attempts_fails_with_the_last_error(
    client: TestClient, auth: Headers, uploaded: str, runtime: Runtime
) -> None:
    job_id = _queued_job(client, auth, uploaded)
    max_attempts = client.get(f"/v1/jobs/{job_id}", headers=auth).json()["max_attempts"]
    assert max_attempts == runtime.settings.job_max_attempts
    _dead_worker(runtime, job_id, attempts=max_attempts, error="OSError: disk full")
    assert reap(runtime) == []
    job = client.get(f"/v1/jobs/{job_id}", headers=auth).json()
    assert job["status"] == "failed" and job["finished_at"]
    assert job["error"]["message"] == "OSError: disk full"


def test_a_job_whose_workers_all_died_fails_saying_so(
    client: TestClient, auth: Headers, uploaded: str, runtime: Runtime
) -> None:
    job_id = _queued_job(client, auth, uploaded)
    _dead_worker(runtime, job_id, attempts=runtime.settings.job_max_attempts)
    reap(runtime)
    job = client.get(f"/v1/jobs/{job_id}", headers=auth).json()
    assert job["status"] == "failed"
    assert "sent no heartbeat" in job["error"]["message"] and "no attempt is left" in job["error"]["message"]


def test_an_expired_job_whose_cancel_was_requested_is_cancelled(
    client: TestClient, auth: Headers, uploaded: str, runtime: Runtime
) -> None:
    job_id = _queued_job(client, auth, uploaded)
    _dead_worker(runtime, job_id, attempts=1)
    assert client.post(f"/v1/jobs/{job_id}/cancel", headers=auth).json()["cancel_requested"]
    assert reap(runtime) == []
    job = client.get(f"/v1/jobs/{job_id}", headers=auth).json()
    assert job["status"] == "cancelled" and job["finished_at"]

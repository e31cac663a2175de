"""What a failed job tells its user: what happened and what to do, never a traceback or a server path.
The trace goes to the log (`ssts.jobs`) with the job id.

Jobs run here by `runner.execute` in the test process, on files of the real storage made faulty:
a damaged stored video (the engine refuses it, naming the file by its storage path) and a
stored file gone (an error that is not the input's)."""

from __future__ import annotations

import logging
import uuid
from typing import Any

import pytest
from sqlalchemy import select

from server.db.engine import transaction
from server.jobs import runner
from server.runtime import Runtime
from server.storage import LocalStorage
from server.surgeries.models import Upload
from ssts_engine import SstsError

from ..testclient import TestClient
from .workers import CALIBRATE

Headers = dict[str, str]


def _calibrate_job(client: TestClient, auth: Headers, surgery_id: str) -> str:
    response = client.post(f"/v1/surgeries/{surgery_id}/jobs", json={"kind": "calibrate", "params": CALIBRATE},
                           headers=auth)
    assert response.status_code == 202, response.text
    return str(response.json()["id"])


def _video(runtime: Runtime) -> Upload:
    with transaction(runtime.sessions) as session:
        video = session.scalars(select(Upload).where(Upload.kind == "video")).one()
        session.expunge(video)
        return video


def _run_until_finished(client: TestClient, runtime: Runtime, auth: Headers, job_id: str) -> dict[str, Any]:
    for _ in range(runtime.settings.job_max_attempts):
        runner.execute(runtime, uuid.UUID(job_id))
        job: dict[str, Any] = client.get(f"/v1/jobs/{job_id}", headers=auth).json()
        if job["status"] != "queued":
            return job
    raise AssertionError(f"job {job_id} still queued after its attempts")


def _assert_nothing_of_the_server(error: dict[str, Any], storage: LocalStorage) -> None:
    assert set(error) == {"message"}, error
    message = error["message"]
    for leak in ("Traceback", 'File "', str(storage.root), "sha256/", ".py", "/tmp/", "Error:"):
        assert leak not in message, (leak, message)


def test_an_engine_refusal_keeps_its_words_without_the_storage_path(
    client: TestClient, auth: Headers, uploaded: str, runtime: Runtime, storage: LocalStorage,
    caplog: pytest.LogCaptureFixture,
) -> None:
    stored = storage.path_of(_video(runtime).storage_key)
    stored.write_bytes(b"no longer a video")
    job_id = _calibrate_job(client, auth, uploaded)
    with caplog.at_level(logging.ERROR, logger="ssts.jobs"):
        job = _run_until_finished(client, runtime, auth, job_id)
    assert job["status"] == "failed" and job["attempts"] == 1, job  # a refusal is not tried again
    message = job["error"]["message"]
    assert message.startswith("the surgery's stored video cannot be read (cannot open as a video"), message
    assert "upload the video again" in message
    _assert_nothing_of_the_server(job["error"], storage)
    logged = [r for r in caplog.records if r.name == "ssts.jobs" and job_id in r.getMessage()]
    assert logged and logged[-1].exc_info is not None  # the trace, under the job id
    assert str(stored) in caplog.text  # the operator sees which file


def test_an_unexpected_error_names_the_job_and_what_to_do(
    client: TestClient, auth: Headers, uploaded: str, runtime: Runtime, storage: LocalStorage,
    caplog: pytest.LogCaptureFixture,
) -> None:
    timestamps = _video(runtime).timestamps_key
    assert timestamps is not None
    storage.path_of(timestamps).unlink()  # a stored file gone from under its row: the server's fault
    job_id = _calibrate_job(client, auth, uploaded)
    with caplog.at_level(logging.WARNING, logger="ssts.jobs"):
        job = _run_until_finished(client, runtime, auth, job_id)
    assert job["status"] == "failed" and job["attempts"] == runtime.settings.job_max_attempts, job
    message = job["error"]["message"]
    assert f"job {job_id} stopped on an unexpected error in the server" in message
    assert "run the job again" in message and "give the operator the job id" in message
    _assert_nothing_of_the_server(job["error"], storage)
    traces = [r for r in caplog.records if r.name == "ssts.jobs" and job_id in r.getMessage() and r.exc_info]
    assert len(traces) == runtime.settings.job_max_attempts  # each attempt's trace is logged
    assert "StorageError: no stored file" in caplog.text


@pytest.mark.parametrize(
    ("said", "told"),
    [
        ("/srv/ssts/storage/sha256/ab/cd: cannot open as a video", "(a file on the server): cannot open as a video"),
        ("weights /root/.cache/torch/hub/resnet.pth are missing", "weights (a file on the server) are missing"),
        ("DELETE /v1/surgeries/abc/joints first, then upload", "DELETE /v1/surgeries/abc/joints first, then upload"),
        ("frames 0-3/4 missing at 2.5 MB/s, see docs/surgery-format.md",
         "frames 0-3/4 missing at 2.5 MB/s, see docs/surgery-format.md"),
    ],
)
def test_file_paths_in_an_engine_message_are_removed(said: str, told: str) -> None:
    assert runner.client_error(uuid.uuid4(), SstsError(said)) == told


def test_an_unexpected_error_says_nothing_of_itself() -> None:
    job_id = uuid.uuid4()
    told = runner.client_error(job_id, FileNotFoundError(2, "No such file", "/srv/ssts/storage/sha256/ab/cd"))
    assert str(job_id) in told and "/srv" not in told and "FileNotFoundError" not in told

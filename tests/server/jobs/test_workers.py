"""Jobs run by real worker processes (`ssts worker`), on the embedded SQLite queue and on Redis.

The engine work is kept tiny (5 frames, one search iteration, one epoch): these tests are
about the lifecycle, not the science. Workers run with a 3 s lease and 0.5 s heartbeats.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from sqlalchemy import func, select

from server.app import create_app
from server.calibrations.models import Calibration
from server.config import Settings
from server.db.engine import transaction
from server.runtime import Runtime
from server.segmentations.models import Segmentation
from server.trained_models.models import TrainedModel
from ssts_engine.io import decode_mask_png
from ssts_engine.segmentation import checkpoint_from_bytes

from ..helpers import Inputs, api_processes
from ..testclient import TestClient
from .workers import CALIBRATE, PIPELINE, TRAIN_WITH_GRABCUT_LABELS, settings_env, wait_for, worker_pid, worker_process

pytestmark = pytest.mark.slow  # runs pipelines in worker processes

REDIS_URL = os.environ.get("SSTS_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")
Headers = dict[str, str]


def post_job(client: TestClient, surgery_id: str, headers: Headers, kind: str, params: dict[str, Any]) -> str:
    response = client.post(f"/v1/surgeries/{surgery_id}/jobs", json={"kind": kind, "params": params}, headers=headers)
    assert response.status_code == 202, response.text
    return str(response.json()["id"])


def rows(runtime: Runtime, model: type[Any]) -> int:
    with transaction(runtime.sessions) as session:
        return session.scalar(select(func.count()).select_from(model)) or 0


def test_pipeline_end_to_end(
    client: TestClient, auth: Headers, uploaded: str, settings: Settings, runtime: Runtime,
    inputs: Inputs, tmp_path: Path,
) -> None:
    log = tmp_path / "worker.log"
    # Queued before any worker runs: a calibration whose video is then removed fails with its reason.
    doomed = post_job(client, uploaded, auth, "calibrate", CALIBRATE)
    assert client.delete(f"/v1/surgeries/{uploaded}/video", headers=auth).status_code == 204
    with worker_process(settings, log):
        failed = wait_for(client, doomed, auth, log=log)
        assert failed["status"] == "failed", failed
        assert "video or joint log was removed" in failed["error"]["message"]
        assert "traceback" not in failed["error"]  # the trace is in the worker's log only
        assert failed["attempts"] == 1  # a refusal is not retried

        assert client.put(f"/v1/surgeries/{uploaded}/video", content=inputs.video, headers=auth).status_code == 200
        # The profile's default training: labels refined by GrabCut.
        job_id = post_job(client, uploaded, auth, "pipeline", {**PIPELINE, "train": TRAIN_WITH_GRABCUT_LABELS})
        seen_phases: set[str] = set()

        def finished(job: dict[str, Any]) -> bool:
            if job["phase"]:
                seen_phases.add(job["phase"])
            return job["status"] in ("succeeded", "failed", "cancelled")

        job = wait_for(client, job_id, auth, finished, log=log)
        assert job["status"] == "succeeded", job
        assert job["progress"] == 1.0 and job["phase"] == "segment" and job["error"] is None
        assert job["started_at"] and job["finished_at"] and job["attempts"] == 1
        assert seen_phases <= {"calibrate", "train", "segment"} and "segment" in seen_phases
        result = job["result"]

        calibration = client.get(f"/v1/surgeries/{uploaded}/calibration", headers=auth).json()
        latest = calibration["latest"]
        assert latest["id"] == result["calibration_id"] and latest["version"] == 1
        assert latest["frames"] == [0, 1, 2, 3, 4] and len(latest["T_cam_robot"]) == 4
        assert [c["id"] for c in calibration["items"]] == [latest["id"]]
        trace = client.get(f"/v1/surgeries/{uploaded}/calibrations/{latest['id']}/trace", headers=auth).json()
        assert trace["frames"] == [0, 1, 2, 3, 4] and trace["trace"]
        label = client.get(f"/v1/surgeries/{uploaded}/calibrations/{latest['id']}/labels/2.png", headers=auth)
        assert label.status_code == 200 and label.headers["content-type"] == "image/png"
        assert decode_mask_png(label.content).shape == (570, 760)

        models = client.get(f"/v1/surgeries/{uploaded}/models", headers=auth).json()["items"]
        assert [m["id"] for m in models] == [result["model_id"]]
        assert models[0]["calibration_id"] == latest["id"] and models[0]["metrics"]["epochs_run"] == 1
        download = client.get(f"/v1/surgeries/{uploaded}/models/{result['model_id']}/checkpoint", headers=auth)
        assert download.status_code == 200 and len(download.content) == models[0]["checkpoint_bytes"]
        assert download.headers["content-disposition"] == f'attachment; filename="model-v{models[0]["version"]}.ckpt"'
        assert checkpoint_from_bytes(download.content).calibration["calibration_id"] == latest["id"]

        segmentations = client.get(f"/v1/surgeries/{uploaded}/segmentations", headers=auth).json()["items"]
        assert [s["id"] for s in segmentations] == [result["segmentation_id"]]
        assert segmentations[0]["frame_count"] == 5 and segmentations[0]["model_id"] == result["model_id"]
        mask = client.get(
            f"/v1/surgeries/{uploaded}/segmentations/{result['segmentation_id']}/masks/4.png", headers=auth
        )
        assert set(np.unique(decode_mask_png(mask.content)).tolist()) <= {0, 1}

        # A segment job alone takes the latest model; a second version is listed beside the first.
        again = wait_for(client, post_job(client, uploaded, auth, "segment", {"frames": [1, 3]}), auth, log=log)
        assert again["status"] == "succeeded", again
        assert again["params"]["model_id"] == result["model_id"]
        listed = client.get(f"/v1/surgeries/{uploaded}/segmentations", headers=auth).json()["items"]
        assert [s["version"] for s in listed] == [2, 1] and listed[0]["frame_count"] == 2


def test_cancel_stops_a_running_job(
    client: TestClient, auth: Headers, uploaded: str, settings: Settings, runtime: Runtime, tmp_path: Path
) -> None:
    log = tmp_path / "worker.log"
    with worker_process(settings, log):
        calibrated = wait_for(client, post_job(client, uploaded, auth, "calibrate", CALIBRATE), auth, log=log)
        assert calibrated["status"] == "succeeded", calibrated
        # Enough epochs that it is still running when the cancel arrives; it reports after each epoch.
        job_id = post_job(client, uploaded, auth, "train", {"epochs": 10000, "grabcut_labels": False})
        wait_for(client, job_id, auth, lambda j: j["status"] == "running" and j["progress"] > 0, log=log)
        response = client.post(f"/v1/jobs/{job_id}/cancel", headers=auth)
        assert response.status_code == 200 and response.json()["cancel_requested"]
        job = wait_for(client, job_id, auth, timeout=30, log=log)
    assert job["status"] == "cancelled" and job["finished_at"] and job["error"] is None
    assert rows(runtime, TrainedModel) == 0


@pytest.fixture
def redis_settings(settings: Settings) -> Settings:
    return settings.model_copy(update={"queue_url": REDIS_URL})


@pytest.fixture
def redis_client(client: TestClient, redis_settings: Settings) -> Iterator[TestClient]:
    """An API on the same database whose queue is Redis (the session's default one is SQLite)."""
    with TestClient(create_app(redis_settings)) as api:
        yield api
        api.app.state.runtime.queue.huey.flush()  # type: ignore[attr-defined]


def test_a_worker_killed_mid_job_is_replaced_and_the_job_succeeds_once(
    redis_client: TestClient, auth: Headers, uploaded: str, redis_settings: Settings, runtime: Runtime,
    tmp_path: Path,
) -> None:
    """Redis queue, two worker processes. A pipeline's worker is SIGKILLed while it trains (its
    calibration already saved); after the lease the pipeline runs again and succeeds, its new
    calibration replacing the first run's: one calibration, model and segmentation per job. A
    calibration job beside it, on the other worker, is untouched."""
    log = tmp_path / "workers.log"
    client = redis_client
    with worker_process(redis_settings, log, workers=2):
        # GrabCut labels first: the training phase lasts long enough to be caught in.
        pipeline = post_job(client, uploaded, auth, "pipeline", {**PIPELINE, "train": TRAIN_WITH_GRABCUT_LABELS})
        beside = post_job(client, uploaded, auth, "calibrate", {**CALIBRATE, "seed": 1})
        training = wait_for(client, pipeline, auth, lambda j: j["phase"] == "train", log=log)
        first_calibration = training["result"]["calibration_id"]
        victim = worker_pid(training)
        os.kill(victim, signal.SIGKILL)
        finished = [wait_for(client, j, auth, timeout=180, log=log) for j in (pipeline, beside)]
    assert [j["status"] for j in finished] == ["succeeded", "succeeded"], finished
    again, other = finished
    assert again["attempts"] == 2 and other["attempts"] == 1
    assert again["result"]["calibration_id"] != first_calibration  # replaced by the re-run
    with transaction(runtime.sessions) as session:
        made = session.execute(select(Calibration.id, Calibration.job_id, Calibration.version)).all()
        models = session.scalars(select(TrainedModel.job_id)).all()
        segmentations = session.scalars(select(Segmentation.job_id)).all()
    assert sorted(str(job_id) for _, job_id, _ in made) == sorted([pipeline, beside])
    assert sorted(version for _, _, version in made) == [1, 2]
    assert {str(i) for i, _, _ in made} == {again["result"]["calibration_id"], other["result"]["calibration_id"]}
    assert [str(j) for j in models] == [pipeline] and [str(j) for j in segmentations] == [pipeline]
    listed = client.get(f"/v1/surgeries/{uploaded}/calibration", headers=auth).json()["items"]
    assert len(listed) == 2


def test_jobs_queued_across_a_restart_all_run(
    client: TestClient, auth: Headers, uploaded: str, settings: Settings, runtime: Runtime, tmp_path: Path
) -> None:
    """Jobs queued while no worker runs, then the API restarted: a worker started later runs every one."""
    jobs = [post_job(client, uploaded, auth, "calibrate", {**CALIBRATE, "frames": "0-2", "seed": s}) for s in (0, 1)]
    with TestClient(create_app(settings)) as restarted:  # a second server process on the same data
        jobs.append(post_job(restarted, uploaded, auth, "calibrate", {**CALIBRATE, "frames": "0-2", "seed": 2}))
    assert runtime.queue.pending() == 3
    log = tmp_path / "worker.log"
    with worker_process(settings, log):
        finished = [wait_for(client, j, auth, log=log) for j in jobs]
    assert [j["status"] for j in finished] == ["succeeded"] * 3, finished
    assert rows(runtime, Calibration) == 3 and rows(runtime, TrainedModel) == rows(runtime, Segmentation) == 0


def test_the_api_runs_jobs_in_process_by_default(
    client: TestClient, auth: Headers, uploaded: str, settings: Settings, runtime: Runtime
) -> None:
    """`ssts serve`'s default: worker threads inside the API process, no `ssts worker` needed."""
    with TestClient(create_app(settings.model_copy(update={"worker_in_process": True}))) as api:
        job = wait_for(api, post_job(api, uploaded, auth, "calibrate", {**CALIBRATE, "frames": "0-2"}), auth)
    assert job["status"] == "succeeded", job
    assert rows(runtime, Calibration) == 1


def test_serve_with_several_workers_runs_the_jobs_in_the_supervisor(
    auth: Headers, uploaded: str, settings: Settings, runtime: Runtime, tmp_path: Path
) -> None:
    """`ssts serve --workers 2`: two API processes under uvicorn's supervisor answer on one port;
    the command's own process migrated the database before they started (they do not migrate)
    and is the one queue consumer that runs the jobs."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path / "serve.log"
    env = settings_env(settings.model_copy(update={"worker_in_process": True}))
    with log.open("ab") as out:
        server = subprocess.Popen(
            [sys.executable, "-m", "server", "serve", "--port", str(port), "--workers", "2"],
            env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
        )
    try:
        with httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30) as api:
            deadline = time.monotonic() + 120
            while len(api_processes(server.pid)) < 2 or not _ready(api):
                assert server.poll() is None, log.read_text()[-3000:]
                assert time.monotonic() < deadline, f"not serving after 120 s\n{log.read_text()[-3000:]}"
                time.sleep(0.2)
            for pid in api_processes(server.pid):
                environment = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
                assert b"SSTS_WORKER_IN_PROCESS=false" in environment
                assert b"SSTS_MIGRATE_ON_STARTUP=false" in environment
            job_id = post_job(api, uploaded, auth, "calibrate", {**CALIBRATE, "frames": "0-2"})
            job = wait_for(api, job_id, auth, log=log)
            assert job["status"] == "succeeded", job
            assert worker_pid(job) == server.pid
            assert api.get(f"/v1/surgeries/{uploaded}/calibration", headers=auth).json()["items"][0]["version"] == 1
        assert len(api_processes(server.pid)) == 2
        assert rows(runtime, Calibration) == 1
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(timeout=30)
    assert "Stopping parent process" in log.read_text()


def _ready(api: httpx.Client) -> bool:
    try:
        return api.get("/readyz").status_code == 200
    except httpx.TransportError:
        return False

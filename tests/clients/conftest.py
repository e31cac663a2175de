"""The client against a real server: uvicorn serving `create_app(Settings(...))` in a thread on
a free port, on a temporary SQLite database and storage folder, with its in-process worker.

One server for the session; each test gets a token of an organisation of its own, so tests
never see each other's surgeries. The synthetic surgery (video, joint log, description) is
tests/server's. One tiny pipeline (5 frames, one search iteration, one epoch) runs once per
session, for the tests that read results.
"""

from __future__ import annotations

import io
import os
import secrets
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
import uvicorn
from numpy.typing import NDArray
from rich.console import Console

from clients import Client, Job
from server.app import create_app
from server.auth.service import create_token
from server.config import Settings
from server.db.engine import transaction
from server.runtime import Runtime
from ssts_engine.synth import SyntheticSurgeryFiles

from ..server import conftest as server_fixtures
from ..server.exports.conftest import build_mask, save_segmentation
from ..server.jobs.workers import CALIBRATE, PIPELINE
from . import labelstudio_server

# The synthetic surgery of tests/server (session fixtures: a 30-frame phantom surgery's files).
synthetic = server_fixtures.synthetic
description = server_fixtures.description
# A real Label Studio, started once for the session (tests/clients/labelstudio_server.py).
labelstudio = labelstudio_server.labelstudio


@dataclass
class LiveServer:
    url: str
    runtime: Runtime

    def token(self, org: str | None = None) -> str:
        """A new token of `org` (a new organisation when None), made by the server's token service."""
        with transaction(self.runtime.sessions) as session:
            return create_token(session, org or f"org-{secrets.token_hex(4)}", "client tests").secret


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    data_dir = tmp_path_factory.mktemp("client-server")
    settings = Settings(
        data_dir=data_dir,
        queue_name=f"ssts-client-test-{os.getpid()}-{secrets.token_hex(4)}",
        worker_in_process=True,
        workers=1,
        job_lease_s=30.0,
        job_heartbeat_s=1.0,
        job_progress_interval_s=0.2,
        device="cpu",
        calibration_workers=1,
        max_upload_bytes=4 * 1024 * 1024,  # small, so a test can go over it (the video is 0.8 MB)
    )
    app = create_app(settings)
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))  # bound here, so the port is known and nobody else takes it
    port = sock.getsockname()[1]
    uv = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=uv.run, kwargs={"sockets": [sock]}, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not uv.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the test server did not start")
        time.sleep(0.05)
    try:
        yield LiveServer(f"http://127.0.0.1:{port}", app.state.runtime)
    finally:
        uv.should_exit = True
        thread.join(timeout=60)
        sock.close()


@pytest.fixture
def token(server: LiveServer) -> str:
    return server.token()


@pytest.fixture
def client(server: LiveServer, token: str) -> Iterator[Client]:
    with Client(server.url, token) as c:
        yield c


@pytest.fixture
def surgery_id(client: Client, description: dict[str, Any]) -> str:
    return client.surgeries.create(description).id


@pytest.fixture
def uploaded(client: Client, surgery_id: str, synthetic: SyntheticSurgeryFiles) -> str:
    """A surgery with its video and joint log uploaded."""
    client.surgeries.upload_video(surgery_id, synthetic.video)
    client.surgeries.upload_joints(surgery_id, synthetic.joints)
    return surgery_id


@dataclass
class PipelineRun:
    """A finished tiny pipeline, and two jobs that were queued behind it: one whose video was
    deleted before it ran (so it failed), one cancelled while queued."""

    token: str
    surgery_id: str
    job: Job
    failed_job_id: str
    cancelled_job_id: str
    progress_output: str


@pytest.fixture(scope="session")
def pipeline(
    server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]
) -> PipelineRun:
    token = server.token()
    with Client(server.url, token) as client:
        surgeries = []
        for _ in range(2):
            surgery = client.surgeries.create(description)
            client.surgeries.upload_video(surgery.id, synthetic.video)
            client.surgeries.upload_joints(surgery.id, synthetic.joints)
            surgeries.append(surgery.id)
        job = client.jobs.create(surgeries[0], "pipeline", PIPELINE)
        # The one worker is busy with the pipeline for seconds: these two wait in the queue.
        doomed = client.jobs.create(surgeries[1], "calibrate", CALIBRATE)
        client.surgeries.delete_video(surgeries[1])
        queued = client.jobs.create(surgeries[0], "calibrate", CALIBRATE)
        assert client.jobs.cancel(queued.id).status == "cancelled"
        screen = io.StringIO()
        console = Console(file=screen, force_terminal=True, width=160)
        done = client.jobs.wait(job.id, progress=True, timeout=600, poll_s=0.2, console=console)
    return PipelineRun(token, surgeries[0], done, doomed.id, queued.id, screen.getvalue())


@pytest.fixture
def pipeline_client(server: LiveServer, pipeline: PipelineRun) -> Iterator[Client]:
    with Client(server.url, pipeline.token) as c:
        yield c


@dataclass
class Segmented:
    """A surgery (with its video) and a segmentation of known, non-empty masks of its one arm."""

    token: str
    surgery_id: str
    segmentation_id: str
    labels: list[str]


@pytest.fixture(scope="session")
def segmented(server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]) -> Segmented:
    """Saved as a segment job saves (tests/server/exports' helper: real rows, real files), so
    that every pixel is known and each frame shows the arm."""
    token = server.token()
    with Client(server.url, token) as client:
        surgery = client.surgeries.create(description)
        video = client.surgeries.upload_video(surgery.id, synthetic.video)
    height, width = int(video.info["height"]), int(video.info["width"])
    masks = {i: build_mask(i, height, width).astype(np.uint8) for i in (0, 1, 2, 3, 4)}  # label 1: arm 0
    sid = save_segmentation(server.runtime, surgery.id, masks, encoding="arms")
    return Segmented(token, surgery.id, sid, [str(arm["name"]) for arm in description["robot"]["arms"]])


@pytest.fixture
def segmented_client(server: LiveServer, segmented: Segmented) -> Iterator[Client]:
    with Client(server.url, segmented.token) as c:
        yield c


@dataclass
class TwoArms:
    """A surgery of two arms (the synthetic one's `left` and a copy, `right`) whose video is
    uploaded, and a segmentation of frames 0-4 saved as label maps (0 background, 1 left,
    2 right; `right` absent from frame 3), kept here as the truth to compare with."""

    token: str
    surgery_id: str
    segmentation_id: str
    labels: list[str]
    label_maps: dict[int, NDArray[np.uint8]]
    width: int
    height: int
    frame_count: int


@pytest.fixture(scope="session")
def two_arms(server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]) -> TwoArms:
    left = description["robot"]["arms"][0]
    right = {**left, "name": "right", "joints": {k: f"right.{k}" for k in left["joints"]}}
    doc = {**description, "robot": {**description["robot"], "arms": [left, right]}}
    token = server.token()
    with Client(server.url, token) as client:
        surgery = client.surgeries.create(doc)
        video = client.surgeries.upload_video(surgery.id, synthetic.video)
    height, width = int(video.info["height"]), int(video.info["width"])
    maps = {}
    for i in range(5):
        label_map = build_mask(i, height, width).astype(np.uint8)
        if i != 3:
            top = 3 * height // 4
            band = np.zeros((height, width), dtype=bool)
            band[top : top + 20, 10 + 5 * i : 60 + 5 * i] = True
            label_map[band & (label_map == 0)] = 2
        maps[i] = label_map
    sid = save_segmentation(server.runtime, surgery.id, maps, encoding="arms")
    return TwoArms(token, surgery.id, sid, ["left", "right"], maps, width, height, int(video.info["frame_count"]))


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """A test on the session's pipeline run is slow: the run takes half a minute or more."""
    for item in items:
        if "pipeline" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.slow)

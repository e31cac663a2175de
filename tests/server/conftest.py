"""The server through HTTP on a real, migrated database: every test runs on SQLite and on PostgreSQL
(but the job flows marked POSTGRESQL_ONLY, see databases.py).

One app per database for the session (its start-up applies the migrations); after each
test the tables are emptied and the storage folder removed. The synthetic surgery
(video, joint log, description) is generated once per session.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from server.app import create_app
from server.auth.service import create_token
from server.config import Settings
from server.db.engine import transaction
from server.db.metadata import metadata
from server.runtime import Runtime
from server.storage import LocalStorage
from ssts_engine.synth import SyntheticSurgeryFiles, generate, preset, write_synthetic_surgery

from .databases import KINDS, fresh_database
from .helpers import Inputs
from .testclient import TestClient


@pytest.fixture(scope="session")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> SyntheticSurgeryFiles:
    """A 30-frame phantom surgery as a user would upload it: video.mp4, joints.csv, surgery.json."""
    spec = preset("phantom", seed=0, frame_count=30)
    return write_synthetic_surgery(generate(spec), tmp_path_factory.mktemp("synth"))


@pytest.fixture(scope="session")
def description(synthetic: SyntheticSurgeryFiles) -> dict[str, Any]:
    doc: dict[str, Any] = json.loads(synthetic.surgery.read_text())
    return doc


@pytest.fixture(scope="session", params=KINDS)
def database_url(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    with fresh_database(request.param, tmp_path_factory.mktemp("db")) as url:
        yield url


@pytest.fixture(scope="session")
def settings(database_url: str, tmp_path_factory: pytest.TempPathFactory) -> Settings:
    data_dir = tmp_path_factory.mktemp("data")
    # No in-process worker: jobs stay queued unless a test starts real worker processes
    # (tests/server/jobs/workers.py). A queue name of this session's own keeps runs apart on Redis.
    return Settings(
        data_dir=data_dir,
        database_url=database_url,
        storage_dir=data_dir / "storage",
        queue_name=f"ssts-test-{os.getpid()}-{secrets.token_hex(4)}",
        worker_in_process=False,
        job_lease_s=3.0,
        job_heartbeat_s=0.5,
        job_progress_interval_s=0.2,
        device="cpu",
        calibration_workers=1,
    )


@pytest.fixture(scope="session")
def _session_client(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings)) as client:  # the lifespan migrates the fresh database
        yield client


@pytest.fixture
def client(_session_client: TestClient) -> Iterator[TestClient]:
    yield _session_client
    runtime: Runtime = _session_client.app.state.runtime  # type: ignore[attr-defined]
    with transaction(runtime.sessions) as session:
        for table in reversed(metadata.sorted_tables):
            session.execute(table.delete())
    runtime.queue.huey.flush()  # ids of jobs this test left queued
    shutil.rmtree(runtime.settings.storage_dir, ignore_errors=True)


@pytest.fixture
def runtime(client: TestClient) -> Runtime:
    rt: Runtime = client.app.state.runtime  # type: ignore[attr-defined]
    return rt


@pytest.fixture
def storage(runtime: Runtime) -> LocalStorage:
    assert isinstance(runtime.storage, LocalStorage)
    return runtime.storage


@pytest.fixture
def make_token(runtime: Runtime) -> Callable[..., str]:
    def make(org: str, name: str = "") -> str:
        with transaction(runtime.sessions) as session:
            return create_token(session, org, name).secret

    return make


@pytest.fixture
def auth(make_token: Callable[..., str]) -> dict[str, str]:
    """Headers of a token of organisation 'org-a'."""
    return {"Authorization": f"Bearer {make_token('org-a')}"}


@pytest.fixture
def other_auth(make_token: Callable[..., str]) -> dict[str, str]:
    """Headers of a token of organisation 'org-b'."""
    return {"Authorization": f"Bearer {make_token('org-b')}"}


@pytest.fixture
def surgery_id(client: TestClient, auth: dict[str, str], description: dict[str, Any]) -> str:
    response = client.post("/v1/surgeries", json=description, headers=auth)
    assert response.status_code == 201, response.text
    return str(response.json()["id"])


@pytest.fixture(scope="session")
def inputs(synthetic: SyntheticSurgeryFiles) -> Inputs:
    return Inputs(video=synthetic.video.read_bytes(), joints=synthetic.joints.read_bytes())

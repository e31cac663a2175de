"""Health checks answer without a token; readiness fails with a problem that names what is down."""

from pathlib import Path

from server.app import create_app
from server.config import Settings

from ..helpers import assert_problem
from ..testclient import TestClient


def test_liveness_and_readiness_need_no_token(client: TestClient) -> None:
    assert client.get("/healthz").json() == {"status": "ok"}
    ready = client.get("/readyz")
    assert ready.status_code == 200
    assert ready.json() == {"status": "ok", "checks": {"database": "ok", "storage": "ok", "queue": "ok"}}


def test_readiness_fails_when_the_database_is_unreachable(tmp_path: Path) -> None:
    missing = tmp_path / "no" / "such" / "folder" / "db.sqlite3"
    settings = Settings(
        data_dir=tmp_path, database_url=f"sqlite:///{missing}", migrate_on_startup=False, worker_in_process=False
    )
    with TestClient(create_app(settings)) as client:
        assert client.get("/healthz").status_code == 200
        body = assert_problem(client.get("/readyz"), 503, "not-ready", "database:")
        assert body["checks"]["storage"] == "ok"
        assert body["checks"]["database"] != "ok"


def test_readiness_fails_when_the_queue_is_unreachable(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, queue_url="redis://127.0.0.1:1/0", worker_in_process=False)
    with TestClient(create_app(settings)) as client:
        body = assert_problem(client.get("/readyz"), 503, "not-ready", "queue:")
        assert body["checks"]["database"] == "ok"
        assert body["checks"]["queue"] != "ok"

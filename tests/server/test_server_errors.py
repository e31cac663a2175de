"""A 500 that still happens closes its keep-alive connection cleanly: the answer says
`Connection: close`, so a client's next request goes out on a new connection instead of failing
on one the server drops (uvicorn closes the connection of a request whose app raised)."""

from __future__ import annotations

from pathlib import Path

import httpx

from server.app import create_app
from server.config import Settings

from .live import live_server


def test_a_server_error_closes_the_connection_and_the_next_request_is_served(tmp_path: Path) -> None:
    # A database nobody listens on (port 1): every request that needs it fails inside the server.
    unreachable = "postgresql+psycopg://ssts@127.0.0.1:1/none"
    settings = Settings(data_dir=tmp_path, database_url=unreachable, migrate_on_startup=False,
                        worker_in_process=False)
    headers = {"Authorization": "Bearer ssts_x", "Origin": "http://labelstudio.example:8080"}
    with live_server(create_app(settings)) as live, httpx.Client(base_url=live.url, headers=headers) as api:
        for _ in range(5):  # each right after the one before, on the same keep-alive client
            failed = api.get("/v1/surgeries")
            assert failed.status_code == 500, failed.text
            assert failed.headers["content-type"] == "application/problem+json"
            assert failed.headers["connection"] == "close"
            assert "127.0.0.1:1" not in failed.text and "Traceback" not in failed.text
            assert failed.headers["access-control-allow-origin"] == "*"  # the page may read why
            assert api.get("/healthz").status_code == 200

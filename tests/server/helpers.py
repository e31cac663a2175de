"""Assertions the server tests share."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from httpx import Response
from sqlalchemy import func, select

from server.db.engine import transaction
from server.runtime import Runtime
from server.storage import LocalStorage
from server.surgeries.models import Upload

PROBLEM_JSON = "application/problem+json"


@dataclass
class Inputs:
    """The synthetic surgery's files as bytes, and variants of its joint log."""

    video: bytes
    joints: bytes

    def joint_rows(self) -> tuple[str, list[str]]:
        header, *rows = self.joints.decode().splitlines()
        return header, rows


def assert_problem(response: Response, status: int, slug: str, *fragments: str) -> dict[str, Any]:
    """The response is an RFC 9457 problem of this status and type whose detail says each fragment."""
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith(PROBLEM_JSON), response.headers
    body: dict[str, Any] = response.json()
    assert body["type"] == f"/problems/{slug}", body
    assert body["status"] == status
    assert body["title"]
    for fragment in fragments:
        assert fragment in body["detail"], (fragment, body["detail"])
    return body


def upload_count(runtime: Runtime) -> int:
    with transaction(runtime.sessions) as session:
        return session.scalar(select(func.count()).select_from(Upload)) or 0


def stored_files(storage: LocalStorage) -> list[str]:
    """Every file under the storage folder, staging files included."""
    return storage.files()


def api_processes(supervisor: int) -> list[int]:
    """The API processes that `ssts serve --workers N` (pid `supervisor`: uvicorn's supervisor)
    spawned, not multiprocessing's resource tracker."""
    children = []
    for task in Path(f"/proc/{supervisor}/task").iterdir():
        for child in (task / "children").read_text().split():
            command = Path(f"/proc/{child}/cmdline").read_bytes().split(b"\0")
            if b"from multiprocessing.spawn import spawn_main" in b" ".join(command):
                children.append(int(child))
    return children

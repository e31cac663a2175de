"""A real Label Studio for the test session, started once by the repository's own script.

`scripts/labelstudio.sh` (installed by `scripts/setup.sh --test`) starts Label Studio
headless on a free port with a new data folder under the session's tmp path (its database
copied from a migrated template, so a start takes seconds, not a minute of migrations), and
makes both kinds of API token. It is stopped when the session ends.

Where it is not installed the tests that need it skip, saying how to install it; in CI
(`CI` set) they fail instead, so that CI never passes without them.
"""

from __future__ import annotations

import os
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "labelstudio.sh"
# The user the script makes (its defaults, spelled out so the tests know them).
USERNAME = "admin@example.com"
PASSWORD = "local-test-password"
LEGACY_TOKEN = "localtesttoken0123456789abcdef"


@dataclass(frozen=True)
class LabelStudioServer:
    url: str
    legacy_token: str
    pat: str
    username: str
    password: str

    def api(self) -> httpx.Client:
        """An httpx client of Label Studio's API as this user (legacy token), for the tests' own reads."""
        return httpx.Client(base_url=self.url, headers={"Authorization": f"Token {self.legacy_token}"}, timeout=60)

    def create_project(self, label_config: str, title: str = "ssts tests") -> int:
        with self.api() as api:
            response = api.post("/api/projects", json={"title": title, "label_config": label_config})
            response.raise_for_status()
            return int(response.json()["id"])

    def tasks(self, project: int) -> list[dict[str, Any]]:
        """Every task of the project, by id, with `id`, `data` and `total_predictions`."""
        with self.api() as api:
            response = api.get(
                "/api/tasks/", params={"project": project, "page_size": 10000, "include": "id,data,total_predictions"}
            )
            response.raise_for_status()
            return sorted(response.json()["tasks"], key=lambda t: int(t["id"]))

    def predictions(self, task_id: int) -> list[dict[str, Any]]:
        with self.api() as api:
            response = api.get("/api/predictions", params={"task": task_id})
            response.raise_for_status()
            found: list[dict[str, Any]] = response.json()
            return sorted(found, key=lambda p: int(p["id"]))


def unavailable(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI must run the Label Studio tests)", pytrace=False)
    pytest.skip(reason)


def _script(command: str, env: dict[str, str], timeout: float) -> str:
    done = subprocess.run(
        ["bash", str(SCRIPT), command], env=env, capture_output=True, text=True, timeout=timeout, check=False
    )
    if done.returncode != 0:
        pytest.fail(f"scripts/labelstudio.sh {command} failed:\n{done.stdout}\n{done.stderr}", pytrace=False)
    return done.stdout


@pytest.fixture(scope="session")
def labelstudio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LabelStudioServer]:
    home = Path(os.environ.get("SSTS_LS_HOME") or Path.home() / ".cache" / "ssts-labelstudio")
    if not (home / "venv" / "bin" / "label-studio").exists():
        unavailable(f"Label Studio is not installed in {home}/venv: run `scripts/setup.sh --test`")
    data = tmp_path_factory.mktemp("labelstudio")
    env = {
        **os.environ,
        "SSTS_LS_HOME": str(home),
        "SSTS_LS_DATA": str(data),
        "SSTS_LS_PORT": "0",
        "LABEL_STUDIO_USERNAME": USERNAME,
        "LABEL_STUDIO_PASSWORD": PASSWORD,
        "LABEL_STUDIO_USER_TOKEN": LEGACY_TOKEN,
    }
    try:
        started = _script("start", env, timeout=400)
        url = next(line.split(" ", 1)[1] for line in started.splitlines() if line.startswith("url "))
        tokens = dict(line.split(" ", 1) for line in _script("tokens", env, timeout=60).splitlines())
        yield LabelStudioServer(url, tokens["legacy"], tokens["pat"], USERNAME, PASSWORD)
    finally:
        subprocess.run(["bash", str(SCRIPT), "stop"], env=env, capture_output=True, timeout=60, check=False)

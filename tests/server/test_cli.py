"""`ssts token|db|serve`: the commands that talk to the database directly, and the server process."""

from __future__ import annotations

import os
import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from server.cli import main
from server.config import Settings
from server.db import migrate

from .helpers import assert_problem
from .testclient import TestClient


def ssts(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """Run `ssts ARGS` as the console script does, in this process: (exit status, stdout, stderr)."""
    monkeypatch.setattr(sys, "argv", ["ssts", *args])
    monkeypatch.setenv("COLUMNS", "200")
    code = 0
    try:
        main()
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def env(monkeypatch: pytest.MonkeyPatch, client: TestClient, settings: Settings) -> None:
    """The commands' SSTS_* settings: the database the test app serves."""
    monkeypatch.setenv("SSTS_DATA_DIR", str(settings.data_dir))
    monkeypatch.setenv("SSTS_DATABASE_URL", settings.database_url)


def test_token_create_prints_the_token_last_and_it_authenticates(
    env: None, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], client: TestClient
) -> None:
    code, out, err = ssts(monkeypatch, capsys, "token", "create", "--org", "acme", "--name", "ci")
    assert code == 0, err
    token = out.splitlines()[-1]
    assert out == token + "\n"  # stdout is the token alone: TOKEN=$(ssts token create ...)
    assert token.startswith("ssts_") and len(token) > 40
    assert "created organisation 'acme'" in err and "(ci)" in err
    headers = {"Authorization": f"Bearer {token}"}
    assert client.get("/v1/surgeries", headers=headers).status_code == 200

    # A second token joins the existing organisation.
    code, out, err = ssts(monkeypatch, capsys, "token", "create", "--org", "acme")
    assert code == 0 and "created organisation" not in err


def test_token_list_shows_tokens_but_not_secrets(
    env: None, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _, out_a, _ = ssts(monkeypatch, capsys, "token", "create", "--org", "acme", "--name", "laptop")
    _, out_b, _ = ssts(monkeypatch, capsys, "token", "create", "--org", "other")
    secret_a, secret_b = out_a.strip(), out_b.strip()
    code, out, _ = ssts(monkeypatch, capsys, "token", "list")
    assert code == 0
    assert "acme" in out and "other" in out and "laptop" in out
    assert secret_a[:11] in out  # the prefix tells tokens apart
    assert secret_a not in out and secret_b not in out
    code, out, _ = ssts(monkeypatch, capsys, "token", "list", "--org", "other")
    assert "other" in out and "acme" not in out
    code, _, err = ssts(monkeypatch, capsys, "token", "list", "--org", "nobody")
    assert code == 2 and err.strip() == "error: no organisation named 'nobody'"


def test_token_revoke_stops_the_token(
    env: None, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], client: TestClient
) -> None:
    _, out, err = ssts(monkeypatch, capsys, "token", "create", "--org", "acme")
    token = out.strip()
    token_id = err.split("token ", 1)[1].split()[0]
    headers = {"Authorization": f"Bearer {token}"}
    assert client.get("/v1/surgeries", headers=headers).status_code == 200
    code, _, err = ssts(monkeypatch, capsys, "token", "revoke", token_id)
    assert code == 0 and f"revoked token {token_id}" in err
    assert_problem(client.get("/v1/surgeries", headers=headers), 401, "token-invalid", "revoked")
    _, out, _ = ssts(monkeypatch, capsys, "token", "list")
    assert "UTC" in out or "-" in out  # the revoked date is listed


def test_errors_are_one_line_and_exit_2(
    env: None, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = ssts(monkeypatch, capsys, "token", "revoke", "999999")
    assert code == 2
    assert err.strip().splitlines() == ["error: no token with id 999999; `ssts token list` shows the ids"]
    code, _, err = ssts(monkeypatch, capsys, "token", "create", "--org", "  ")
    assert code == 2 and err.strip() == "error: --org must not be empty"
    code, _, err = ssts(monkeypatch, capsys, "token", "create", "--org", "o" * 201)
    assert code == 2 and err.strip().startswith("error: organisation and token names are 1 to 200 characters")


def test_db_upgrade_reports_the_revision(
    env: None, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = ssts(monkeypatch, capsys, "db", "upgrade")
    assert code == 0 and f"is at revision {migrate.head_revision()}" in err


def test_token_create_before_any_server_ran(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    monkeypatch.setenv("SSTS_DATA_DIR", str(tmp_path / "fresh"))
    monkeypatch.delenv("SSTS_DATABASE_URL", raising=False)
    code, out, err = ssts(monkeypatch, capsys, "token", "create", "--org", "first")
    assert code == 0, err
    assert (tmp_path / "fresh" / "ssts.sqlite3").is_file()
    assert out.strip().startswith("ssts_")


def test_unreachable_database_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    monkeypatch.setenv("SSTS_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("SSTS_DATABASE_URL", f"sqlite:///{tmp_path / 'no' / 'folder' / 'x.sqlite3'}")
    code, _, err = ssts(monkeypatch, capsys, "token", "list")
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: cannot open the database sqlite:///")


def test_one_program_with_the_engine_commands(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    code, out, _ = ssts(monkeypatch, capsys, "--help")
    assert code == 0
    for command in ("calibrate", "demo", "token", "db", "serve"):
        assert command in out
    missing = str(tmp_path / "missing")
    args = ["--video", missing, "--joints", missing, "--surgery", missing, "--out", str(tmp_path / "out")]
    code, _, err = ssts(monkeypatch, capsys, "calibrate", *args)
    assert code == 2 and err.startswith("error: surgery description") and len(err.strip().splitlines()) == 1
    # A usage error is one line too.
    code, _, err = ssts(monkeypatch, capsys, "token", "revoke")
    assert code == 2 and err.strip().splitlines() == ["error: Missing argument 'token_id'."]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_serve_runs_the_api(tmp_path: Path) -> None:
    port = _free_port()
    env = {k: v for k, v in os.environ.items() if not k.startswith("SSTS_")} | {"SSTS_DATA_DIR": str(tmp_path)}
    process = subprocess.Popen(
        [sys.executable, "-m", "server", "serve", "--host", "127.0.0.1", "--port", str(port)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                response = httpx.get(f"http://127.0.0.1:{port}/readyz", timeout=2)
                break
            except httpx.TransportError:
                assert process.poll() is None, process.stdout.read().decode() if process.stdout else ""
                assert time.monotonic() < deadline, "the server did not answer within 60 s"
                time.sleep(0.2)
        assert response.status_code == 200
        assert response.json()["checks"] == {"database": "ok", "storage": "ok", "queue": "ok"}
        assert httpx.get(f"http://127.0.0.1:{port}/v1/surgeries", timeout=5).status_code == 401
        # A reverse proxy on this host that terminates TLS: the URLs the server builds say https.
        proxied = httpx.get(f"http://127.0.0.1:{port}/v1/surgeries/", headers={"X-Forwarded-Proto": "https"}, timeout=5)
        assert proxied.status_code == 307
        assert proxied.headers["location"] == f"https://127.0.0.1:{port}/v1/surgeries"
        assert (tmp_path / "ssts.sqlite3").is_file()  # migrated on start-up
    finally:
        process.terminate()
        process.wait(timeout=30)
    # One format for every line, the service's own INFO lines included (server/logs.py).
    lines = process.stdout.read().decode().splitlines() if process.stdout else []
    stamp = r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} INFO "
    assert any(re.fullmatch(stamp + r'uvicorn\.access: 127\.0\.0\.1:\d+ - "GET /readyz HTTP/1\.1" 200', line)
               for line in lines), lines
    assert any(re.fullmatch(stamp + r"ssts\.jobs: in-process worker started .*", line) for line in lines), lines


def test_python_m_server_is_the_ssts_command() -> None:
    done = subprocess.run([sys.executable, "-m", "server", "--help"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert all(command in done.stdout for command in ("serve", "worker", "token", "calibrate", "segment")), done.stdout


def test_the_command_loads_without_torch() -> None:
    """`ssts serve`, `ssts token` and `ssts migrate` start without torch (two seconds); a worker
    imports it with the first job that trains or segments."""
    probe = "import sys\nimport server.cli\nprint('torch' in sys.modules)\n"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"


@pytest.mark.slow
def test_an_api_process_without_the_worker_does_not_import_torch(tmp_path: Path) -> None:
    """The API processes of `ssts serve --workers N` start without the engine's torch, which
    only the job worker needs (it doubles their start-up)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("SSTS_")} | {
        "SSTS_DATA_DIR": str(tmp_path), "SSTS_WORKER_IN_PROCESS": "false"}
    probe = (
        "import sys\n"
        "from starlette.testclient import TestClient\n"
        "from server.app import create_app\n"
        "with TestClient(create_app()) as client:\n"
        "    assert client.get('/readyz').status_code == 200\n"
        "print(sorted(m for m in ('torch', 'ssts_engine.segmentation') if m in sys.modules))\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"

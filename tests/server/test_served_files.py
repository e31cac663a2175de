"""What a real `ssts serve` leaves on disk: nothing of an upload it was killed in (SIGKILL), and
its data files private (0600 files, 0700 folders) under the usual 0022 umask."""

from __future__ import annotations

import json
import os
import signal
import socket
import stat
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from ssts_engine.synth import SyntheticSurgeryFiles

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(sys.platform != "linux", reason="the modes and signals are POSIX's"),
]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """`ssts serve` on the embedded defaults (SQLite, local storage) in `data_dir`, umask 0022."""

    def __init__(self, data_dir: Path, log: Path) -> None:
        self.data_dir, self.log = data_dir, log
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("SSTS_")} | {
            "SSTS_DATA_DIR": str(data_dir),
            "SSTS_WORKER_IN_PROCESS": "false",
            "SSTS_UPLOAD_CHUNK_BYTES": "4096",  # the first bytes reach the staging file at once
        }
        self.port = _free_port()
        self.process: subprocess.Popen[bytes] | None = None

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def command(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "server", *args], env=self.env, capture_output=True,
                              text=True, check=True, timeout=120)

    def start(self) -> None:
        with self.log.open("ab") as out:
            self.process = subprocess.Popen(
                ["sh", "-c", 'umask 022 && exec "$0" -m server serve --port "$1"', sys.executable, str(self.port)],
                env=self.env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
            )
        deadline = time.monotonic() + 120
        while True:
            try:
                if httpx.get(f"{self.base}/healthz", timeout=5).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            assert self.process.poll() is None, self.log.read_text()[-3000:]
            assert time.monotonic() < deadline, self.log.read_text()[-3000:]
            time.sleep(0.2)

    def kill(self, sig: signal.Signals = signal.SIGKILL) -> None:
        if self.process is not None and self.process.poll() is None:
            os.killpg(self.process.pid, sig)
            self.process.wait(timeout=60)


@pytest.fixture
def server(tmp_path: Path) -> Iterator[Server]:
    served = Server(tmp_path / "data", tmp_path / "serve.log")
    try:
        yield served
    finally:
        served.kill()


def _surgery(server: Server, synthetic: SyntheticSurgeryFiles) -> tuple[dict[str, str], str]:
    token = server.command("token", "create", "--org", "files").stdout.strip().splitlines()[-1]
    headers = {"Authorization": f"Bearer {token}"}
    description: dict[str, Any] = json.loads(synthetic.surgery.read_text())
    created = httpx.post(f"{server.base}/v1/surgeries", json=description, headers=headers, timeout=30)
    assert created.status_code == 201, created.text
    return headers, str(created.json()["id"])


def _half_upload(server: Server, headers: dict[str, str], surgery_id: str, video: bytes) -> socket.socket:
    """A PUT of the video that sends half its bytes and stops; returns the open connection."""
    connection = socket.create_connection(("127.0.0.1", server.port))
    head = (f"PUT /v1/surgeries/{surgery_id}/video HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n"
            f"Authorization: {headers['Authorization']}\r\nContent-Type: video/mp4\r\n"
            f"Content-Length: {len(video)}\r\n\r\n")
    connection.sendall(head.encode() + video[: len(video) // 2])
    return connection


def _staging_files(server: Server) -> list[Path]:
    staging = server.data_dir / "storage" / ".staging"
    return sorted(staging.iterdir()) if staging.is_dir() else []


def _wait_for_part(server: Server) -> Path:
    deadline = time.monotonic() + 30
    while True:
        parts = [p for p in _staging_files(server) if p.suffix == ".part" and p.stat().st_size > 0]
        if parts:
            return parts[0]
        assert time.monotonic() < deadline, f"no staging file written\n{server.log.read_text()[-3000:]}"
        time.sleep(0.05)


def test_a_half_written_upload_of_a_killed_server_is_removed_at_restart(
    server: Server, synthetic: SyntheticSurgeryFiles
) -> None:
    server.start()
    headers, surgery_id = _surgery(server, synthetic)
    connection = _half_upload(server, headers, surgery_id, synthetic.video.read_bytes())
    try:
        part = _wait_for_part(server)
        assert _mode(part) == 0o600
        server.kill(signal.SIGKILL)
    finally:
        connection.close()
    assert part.exists()  # SIGKILL ran no clean-up
    server.start()
    assert _staging_files(server) == []
    # The restarted server takes the upload again, whole, and leaves its files private.
    for kind, path in (("video", synthetic.video), ("joints", synthetic.joints)):
        done = httpx.put(f"{server.base}/v1/surgeries/{surgery_id}/{kind}", content=path.read_bytes(),
                         headers=headers, timeout=120)
        assert done.status_code == 200, done.text
    assert _staging_files(server) == []
    _assert_private(server.data_dir)


def test_a_starting_server_leaves_another_ones_live_upload_alone(
    server: Server, synthetic: SyntheticSurgeryFiles, tmp_path: Path
) -> None:
    """Two servers share the data folder: the second one's start-up sweep must not take the
    first one's upload in progress, however long it has been idle."""
    server.start()
    headers, surgery_id = _surgery(server, synthetic)
    video = synthetic.video.read_bytes()
    connection = _half_upload(server, headers, surgery_id, video)
    second = Server(server.data_dir, tmp_path / "second.log")
    try:
        part = _wait_for_part(server)
        hours_ago = time.time() - 24 * 3600
        os.utime(part, (hours_ago, hours_ago))
        second.start()
        assert part.exists()
        connection.sendall(video[len(video) // 2:])
        answer = connection.recv(65536)
        assert answer.startswith(b"HTTP/1.1 200"), answer[:500]
    finally:
        connection.close()
        second.kill()
    assert _staging_files(server) == []


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _assert_private(data: Path) -> None:
    """The database, the queue, the stored files: 0600; the data folder and every storage folder: 0700."""
    files = [data / "ssts.sqlite3", data / "huey.sqlite3"]
    files += [p for p in data.iterdir() if p.name.endswith(("-wal", "-shm"))]
    stored = [p for p in (data / "storage").rglob("*") if p.is_file()]
    assert len(stored) >= 3  # the video, its timestamps, the joint log
    folders = [data, data / "storage", *(p for p in (data / "storage").rglob("*") if p.is_dir())]
    assert {str(p): _mode(p) for p in files + stored} == {str(p): 0o600 for p in files + stored}
    assert {str(p): _mode(p) for p in folders} == {str(p): 0o700 for p in folders}

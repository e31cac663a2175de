"""`ssts serve --processes N` as a real command: its API processes share the connections, one
that dies is replaced, and a port it cannot take is one error line."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from .helpers import api_processes

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="the balanced API processes are Linux's (SO_REUSEPORT)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _env(data_dir: Path) -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("SSTS_")} | {
        "SSTS_DATA_DIR": str(data_dir), "SSTS_WORKER_IN_PROCESS": "false"}


def _command(port: int, processes: int) -> list[str]:
    return [sys.executable, "-m", "server", "serve", "--port", str(port), "--processes", str(processes)]


class Served:
    def __init__(self, process: subprocess.Popen[bytes], port: int, log: Path) -> None:
        self.process, self.port, self.log = process, port, log

    def wait_for(self, processes: int, *, other_than: frozenset[int] = frozenset()) -> list[int]:
        """The API processes, once `processes` of them (none of `other_than`) are up and the port answers."""
        deadline = time.monotonic() + 120
        while True:
            pids = api_processes(self.process.pid)
            if (len(pids) == processes and not other_than & set(pids) and _listeners(self.port) == processes
                    and self._ready()):
                return pids
            assert self.process.poll() is None, self.log.read_text()[-3000:]
            assert time.monotonic() < deadline, f"not serving after 120 s\n{self.log.read_text()[-3000:]}"
            time.sleep(0.2)

    def _ready(self) -> bool:
        try:
            return httpx.get(f"http://127.0.0.1:{self.port}/healthz", timeout=5).status_code == 200
        except httpx.TransportError:
            return False


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Served]:
    port = _free_port()
    log = tmp_path / "serve.log"
    with log.open("ab") as out:
        process = subprocess.Popen(_command(port, 2), env=_env(tmp_path / "data"), stdout=out,
                                   stderr=subprocess.STDOUT, start_new_session=True)
    try:
        yield Served(process, port, log)
    finally:
        os.killpg(process.pid, signal.SIGTERM)
        process.wait(timeout=60)


def _tcp_sockets(port: int) -> list[tuple[str, str]]:
    """(state, inode) of every IPv4 TCP socket on local `port`, from /proc/net/tcp."""
    found = []
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        fields = line.split()
        if int(fields[1].rsplit(":", 1)[1], 16) == port:
            found.append((fields[3], fields[9]))
    return found


def _listeners(port: int) -> int:
    """The sockets listening on `port`: one an API process once it serves."""
    return sum(state == "0A" for state, _ in _tcp_sockets(port))


def _connections_of(pid: int, port: int) -> int:
    """How many established TCP connections to `port` the process holds (from /proc)."""
    sockets = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        target = os.readlink(fd) if fd.is_symlink() else ""
        if target.startswith("socket:["):
            sockets.add(target[len("socket:["):-1])
    return sum(state == "01" and inode in sockets for state, inode in _tcp_sockets(port))


def test_connections_opened_at_once_are_shared_by_the_api_processes(served: Served) -> None:
    """40 connections opened together, as a labelling tool opens its downloads: each of the
    two processes holds a fair share (with one shared socket, one process took nearly all)."""
    pids = served.wait_for(2)
    connections = [socket.create_connection(("127.0.0.1", served.port)) for _ in range(40)]
    try:
        for c in connections:
            c.sendall(f"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1:{served.port}\r\n\r\n".encode())
        for c in connections:
            assert c.recv(1024).startswith(b"HTTP/1.1 200")  # accepted and answered
        held = [_connections_of(pid, served.port) for pid in pids]
    finally:
        for c in connections:
            c.close()
    assert sum(held) == 40
    assert min(held) >= 8, held  # a fair split is 20/20; 8 or fewer has odds below 1 in 10,000


def test_an_api_process_that_dies_is_replaced(served: Served) -> None:
    first = served.wait_for(2)
    os.kill(first[0], signal.SIGKILL)
    now = served.wait_for(2, other_than=frozenset({first[0]}))
    assert first[1] in now
    assert "exited (code -9)" in served.log.read_text()
    assert httpx.get(f"http://127.0.0.1:{served.port}/readyz", timeout=10).status_code == 200


def test_api_processes_that_keep_exiting_as_they_start_stop_the_command(served: Served) -> None:
    """Three API processes that die within START_UP_S of their start, one after another: the
    supervisor stops starting more and exits with one error line (exit status 2)."""
    killed: set[int] = set()
    seen: set[int] = set()
    deadline = time.monotonic() + 120
    while len(killed) < 3 and served.process.poll() is None:
        assert time.monotonic() < deadline, served.log.read_text()[-3000:]
        seen.update(api_processes(served.process.pid))
        fresh = sorted(seen - killed)
        if fresh:
            os.kill(fresh[0], signal.SIGKILL)
            killed.add(fresh[0])
        time.sleep(0.1)
    assert served.process.wait(timeout=60) == 2
    log = served.log.read_text()
    assert log.rstrip().splitlines()[-1] == (
        "error: the API processes exit as they start (exit code -9); their log lines above say why"), log[-3000:]
    assert len(seen) >= 3
    assert not [pid for pid in seen if Path(f"/proc/{pid}").exists()]  # the one not killed was stopped


def test_a_port_in_use_is_one_error_line(tmp_path: Path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        done = subprocess.run(_command(port, 2), env=_env(tmp_path / "data"), capture_output=True, text=True,
                              timeout=120)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert lines[-1] == f"error: cannot listen on 127.0.0.1:{port}: Address already in use", done.stderr
    assert "Traceback" not in done.stderr

"""A real uvicorn server in a thread (the ASGI server `ssts serve` runs, with its defaults: httptools,
uvloop), and raw sockets that talk to it as slow or careless clients do."""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

import uvicorn
from fastapi import FastAPI


@dataclass
class Live:
    host: str
    port: int

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"


@contextmanager
def live_server(app: FastAPI) -> Iterator[Live]:
    """`app` served on a free port of 127.0.0.1 until the block ends."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.bind(("127.0.0.1", 0))  # bound here, so the port is known and nobody else takes it
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 60
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the test server did not start")
        time.sleep(0.02)
    try:
        yield Live("127.0.0.1", port)
    finally:
        server.should_exit = True
        thread.join(timeout=60)
        sock.close()


@dataclass
class Trickle:
    """A request whose body is sent `piece` bytes every `every` seconds, from a thread, until
    `stop()` or until the server answers; `answer` holds what the server sent back."""

    live: Live
    head: bytes
    piece: bytes = b"x" * 10
    every: float = 0.1
    answer: bytes = b""
    sent: int = 0
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _sock: socket.socket | None = None

    def start(self) -> Trickle:
        self._sock = socket.create_connection((self.live.host, self.live.port), timeout=60)
        self._sock.sendall(self.head)
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        assert self._sock is not None
        next_send = time.monotonic()
        while not self._stop.is_set():
            readable, _, _ = select.select([self._sock], [], [], 0.05)
            if readable:
                try:
                    chunk = self._sock.recv(65536)
                except OSError:
                    return
                if not chunk:
                    return  # closed by the server
                self.answer += chunk
                continue
            if time.monotonic() < next_send:
                continue
            try:
                self._sock.sendall(self.piece)
                self.sent += len(self.piece)
            except OSError:
                self._drain()  # the server closed its side: read what it answered before
                return
            next_send += self.every

    def _drain(self) -> None:
        assert self._sock is not None
        self._sock.settimeout(5)
        try:
            while chunk := self._sock.recv(65536):
                self.answer += chunk
        except OSError:
            pass

    def wait_answer(self, timeout: float) -> bytes:
        """What the server answered within `timeout` seconds (b"" if nothing)."""
        assert self._thread is not None
        self._thread.join(timeout)
        return self.answer

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(10)
        if self._sock is not None:
            self._sock.close()


def send_slowly(live: Live, head: bytes, pieces: list[bytes], every: float) -> bytes:
    """Send `head`, then each piece `every` seconds apart; the answer read in the next 10 s."""
    with socket.create_connection((live.host, live.port), timeout=10) as sock:
        sock.sendall(head)
        for piece in pieces:
            sock.sendall(piece)
            time.sleep(every)
        answer = b""
        try:
            while b"\r\n\r\n" not in answer or not answer.rstrip().endswith(b"}"):
                chunk = sock.recv(65536)
                if not chunk:
                    break
                answer += chunk
        except TimeoutError:
            pass
        return answer


def request_head(method: str, path: str, headers: dict[str, str], length: int | None) -> bytes:
    """An HTTP/1.1 request line and headers: with Content-Length `length`, or chunked when None."""
    lines = [f"{method} {path} HTTP/1.1", "Host: 127.0.0.1", *(f"{k}: {v}" for k, v in headers.items())]
    lines.append(f"Content-Length: {length}" if length is not None else "Transfer-Encoding: chunked")
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def status_of(answer: bytes) -> int | None:
    """The status code of a raw HTTP answer, None if there is none."""
    if not answer.startswith(b"HTTP/1.1 "):
        return None
    return int(answer[9:12])

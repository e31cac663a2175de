"""`ssts serve --processes N`: N API processes on one port, supervised by the command's own process.

One API process serves requests on one core (its event loop and interpreter lock); a machine
with more cores answers more concurrent requests with more processes (docs/benchmarks.md).
Each process builds the app from the environment (`create_app()`). What must happen once
happens here, before any of them starts: the migrations (N processes migrating at once would
race over the schema) and the link-signing key file. The in-process worker
(`SSTS_WORKER_IN_PROCESS`) runs here too, beside the supervisor, so the queue has one consumer
however many API processes there are.

Each API process listens on a socket of its own, all bound to the port with SO_REUSEPORT, so
the kernel spreads new connections over them by their addresses. uvicorn's own supervisor
hands every process one shared socket, and the first process to wake takes every connection
that is waiting: of 50 connections a labelling tool opened at once, 48 went to one of two
processes (docs/benchmarks.md). The price: connections still waiting in the queue of a process
that dies are reset, where a shared socket would have let another take them. Where SO_REUSEPORT
does not balance (not Linux), uvicorn's supervisor runs instead.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import socket
import sys
import threading
import time
from multiprocessing.connection import wait
from multiprocessing.process import BaseProcess
from types import FrameType

from ssts_engine import SstsError

from .config import Settings
from .logs import LOG_CONFIG, configure_logging
from .runtime import Runtime

log = logging.getLogger("ssts.server")

# What every API process is told: the supervisor migrated and runs the jobs.
API_PROCESS_ENVIRONMENT = {"SSTS_WORKER_IN_PROCESS": "false", "SSTS_MIGRATE_ON_STARTUP": "false"}
# An API process that exits sooner than this after it started failed to start; so many such
# exits in a row stop the command instead of starting it again and again.
START_UP_S = 20.0
FAILED_STARTS = 3
STOP_TIMEOUT_S = 30.0


class ApiProcessesFailed(SstsError):
    """The API processes cannot listen on the port, or keep exiting as they start."""


def serve_processes(runtime: Runtime, host: str, port: int, processes: int) -> None:
    """Serve with `processes` API processes until SIGINT/SIGTERM. `runtime` is the supervisor's
    own, already migrated; it runs the in-process worker when the settings ask for one."""
    from .jobs.worker import InProcessWorker  # the API processes, which import this module, need none of it

    configure_logging()  # this process's own lines: the supervisor's and the in-process worker's
    settings: Settings = runtime.settings
    if settings.url_signing_key is None:
        runtime.link_signer()  # the key file exists before the processes read it
    worker = InProcessWorker(runtime, settings.workers) if settings.worker_in_process else None
    os.environ.update(API_PROCESS_ENVIRONMENT)  # inherited by the spawned API processes
    if worker is not None:
        worker.start()
    try:
        if sys.platform == "linux":
            ApiProcesses(host, port, processes).run()
        else:
            _serve_with_uvicorns_supervisor(host, port, processes)
    finally:
        if worker is not None:
            worker.stop()


class ApiProcesses:
    """`count` API processes, each on its own SO_REUSEPORT socket; one that dies is replaced."""

    def __init__(self, host: str, port: int, count: int) -> None:
        self.host, self.port, self.count = host, port, count
        self._context = multiprocessing.get_context("spawn")  # a fresh interpreter: no threads, no sockets
        self._stopping = threading.Event()

    def run(self) -> None:
        # Bound but not listening: the port is checked (and held) before any process starts,
        # and this socket takes no connections.
        reserved = reuseport_socket(self.host, self.port)
        previous = {s: signal.signal(s, self._stop) for s in (signal.SIGINT, signal.SIGTERM)}
        processes = [self._start() for _ in range(self.count)]
        started = [time.monotonic()] * self.count
        failed_starts = 0
        try:
            while not self._stopping.is_set():
                wait([p.sentinel for p in processes], timeout=0.5)
                for i, process in enumerate(processes):
                    if process.exitcode is None or self._stopping.is_set():
                        continue
                    lived = time.monotonic() - started[i]
                    failed_starts = failed_starts + 1 if lived < START_UP_S else 0
                    if failed_starts >= FAILED_STARTS:
                        raise ApiProcessesFailed(
                            f"the API processes exit as they start (exit code {process.exitcode}); "
                            "their log lines above say why"
                        )
                    log.warning("API process %s exited (code %s) after %.0f s; starting another",
                                process.pid, process.exitcode, lived)
                    processes[i], started[i] = self._start(), time.monotonic()
        finally:
            log.info("stopping the API processes %s", [p.pid for p in processes])
            _stop_all(processes)
            reserved.close()
            for s, handler in previous.items():
                signal.signal(s, handler)

    def _start(self) -> BaseProcess:
        process = self._context.Process(target=serve_api_process, args=(self.host, self.port), daemon=False)
        process.start()
        log.info("API process %s started", process.pid)
        return process

    def _stop(self, signum: int, frame: FrameType | None) -> None:
        self._stopping.set()


def serve_api_process(host: str, port: int) -> None:
    """One API process (the spawned target): uvicorn on a socket of its own."""
    import uvicorn

    from .config import Settings

    config = uvicorn.Config(
        "server.app:create_app", factory=True, log_config=LOG_CONFIG, proxy_headers=True,
        forwarded_allow_ips=Settings().forwarded_allow_ips,
    )
    uvicorn.Server(config).run(sockets=[reuseport_socket(host, port)])  # uvicorn makes it listen


def reuseport_socket(host: str, port: int) -> socket.socket:
    """A TCP socket bound to (host, port) with SO_REUSEPORT, not listening yet (ApiProcessesFailed
    if it cannot be bound)."""
    try:
        family, kind, proto, _, address = socket.getaddrinfo(
            host, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )[0]
        sock = socket.socket(family, kind, proto)
    except OSError as exc:
        raise ApiProcessesFailed(f"cannot listen on {host}:{port}: {exc}") from exc
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        sock.bind(address)
    except OSError as exc:
        sock.close()
        raise ApiProcessesFailed(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
    return sock


def _stop_all(processes: list[BaseProcess]) -> None:
    """SIGTERM (uvicorn's graceful shutdown), then SIGKILL for any still running after the timeout."""
    for process in processes:
        if process.exitcode is None and process.pid is not None:
            os.kill(process.pid, signal.SIGTERM)
    deadline = time.monotonic() + STOP_TIMEOUT_S
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.exitcode is None:
            process.kill()
            process.join()


def _serve_with_uvicorns_supervisor(host: str, port: int, processes: int) -> None:
    import uvicorn

    uvicorn.run(
        "server.app:create_app", factory=True, host=host, port=port, workers=processes, log_config=LOG_CONFIG,
        # A process that is still importing on a loaded machine is not hung.
        timeout_worker_healthcheck=30,
    )

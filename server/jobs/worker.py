"""Workers: Huey consumers that run job ids from the queue, and the reaper beside them.

- `InProcessWorker`: worker threads inside the API process (`ssts serve`, by default).
- `run_workers`: `ssts worker [--workers N]`, N worker processes (one thread with N = 1)
  under one Huey consumer that restarts a worker process that died.

Every worker process builds its own `Runtime` (database connections are not shared across
a fork). The consumer's process also runs the reaper: a job whose worker died is queued
again once its lease runs out.
"""

from __future__ import annotations

import logging
import os
import threading
import time
import uuid

from huey.consumer import Consumer, ConsumerStopped

from ..config import Settings
from ..runtime import Runtime
from . import runner

log = logging.getLogger("ssts.jobs")


class _Reaper:
    """A thread that calls `runner.reap` every third of a lease."""

    def __init__(self, runtime: Runtime) -> None:
        self.runtime = runtime
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="ssts-reaper", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _loop(self) -> None:
        interval = max(0.2, self.runtime.settings.job_lease_s / 3)
        while not self._stop.wait(interval):
            try:
                runner.reap(self.runtime)
            except Exception:
                log.warning("reaping expired jobs failed; retrying", exc_info=True)


class _ThreadConsumer(Consumer):  # type: ignore[misc]
    """A consumer that leaves the process's signal handlers alone (the API server owns them)."""

    def _set_signal_handlers(self) -> None:
        pass


class InProcessWorker:
    """Worker threads in this process, consuming the runtime's queue."""

    def __init__(self, runtime: Runtime, workers: int = 1) -> None:
        self.runtime = runtime
        self.consumer = _ThreadConsumer(
            runtime.queue.huey, workers=workers, worker_type="thread", periodic=False, check_worker_health=False
        )
        self.reaper = _Reaper(runtime)

    def start(self) -> None:
        self.runtime.queue.set_handler(lambda job_id: runner.execute(self.runtime, job_id))
        self.consumer.start()
        self.reaper.start()
        log.info("in-process worker started (%d thread(s), %s queue)", self.consumer.workers, self.runtime.queue.kind)

    def stop(self) -> None:
        """Stop taking jobs. A job still running is left to its lease: it runs again after a restart."""
        self.reaper.stop()
        self.consumer.stop_flag.set()
        self.runtime.queue.set_handler(None)


class _ProcessRuntimes:
    """The handler of a worker process: a `Runtime` per process, made on its first job."""

    def __init__(self, settings: Settings, parent: Runtime) -> None:
        self.settings = settings
        self._runtimes: dict[int, Runtime] = {os.getpid(): parent}
        self._lock = threading.Lock()

    def __call__(self, job_id: uuid.UUID) -> None:
        pid = os.getpid()
        with self._lock:
            runtime = self._runtimes.get(pid)
            if runtime is None:
                runtime = self._runtimes[pid] = Runtime.from_settings(self.settings)
        runner.execute(runtime, job_id)


def run_workers(settings: Settings, workers: int) -> None:
    """Consume the queue until SIGINT/SIGTERM: `workers` processes (a thread when 1), and the reaper."""
    runtime = Runtime.from_settings(settings)
    runtime.migrate()
    try:
        runtime.queue.set_handler(_ProcessRuntimes(settings, runtime))
        consumer = runtime.queue.huey.create_consumer(
            workers=workers,
            worker_type="process" if workers > 1 else "thread",
            periodic=False,
            health_check_interval=max(1.0, min(10.0, settings.job_lease_s / 3)),
        )
        # Fork the worker processes before any of this process's threads or connections exist.
        runtime.engine.dispose()
        consumer.start()
        reaper = _Reaper(runtime)
        reaper.start()
        kind = "worker processes" if workers > 1 else "worker thread"
        log.info("started %d %s on the %s queue %r", workers, kind, runtime.queue.kind, settings.queue_name)
        checked = time.monotonic()
        try:
            while True:
                checked = consumer.loop(checked)
        except ConsumerStopped:
            pass
        finally:
            reaper.stop()
    finally:
        runtime.close()

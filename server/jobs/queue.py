"""The task queue: Huey, with its SQLite storage (embedded) or Redis storage (deployments).

The queue carries job ids only; the `jobs` table is the truth about each job. `JobQueue`
is what the API enqueues into and what workers consume; both sides register the same one
task, `run_job(job_id)`, by name.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Callable
from typing import Any

from huey import RedisHuey, SqliteHuey
from huey.api import Huey

from ..config import Settings
from ..private_files import private_file, private_folder

log = logging.getLogger("ssts.jobs")

TASK_NAME = "run_job"

# What a delivered job id is handed to (set by `server.jobs.worker` before its consumer starts).
JobHandler = Callable[[uuid.UUID], None]


def make_huey(settings: Settings) -> Huey:
    """Huey for the settings: Redis at `queue_url`, else a SQLite file in the data folder."""
    # results=False: the jobs table holds results; Huey keeps only the queue.
    if settings.queue_url:
        return RedisHuey(settings.queue_name, url=settings.queue_url, results=False)
    queue_file = private_file(private_folder(settings.data_dir) / "huey.sqlite3")  # SQLite would make it 0644
    return SqliteHuey(settings.queue_name, filename=str(queue_file), results=False)


class JobQueue:
    """Enqueue job ids; `huey` is what a consumer runs.

    The handler belongs to the queue, not to the process: two services in one process (two
    apps, or a test's servers) each run their own jobs with their own runtime. Worker
    processes forked by a consumer inherit it.
    """

    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.huey = make_huey(settings)
        self._handler: JobHandler | None = None
        self._task: Any = self.huey.task(name=TASK_NAME)(self._deliver)

    def set_handler(self, handler: JobHandler | None) -> None:
        """Route this queue's delivered job ids to `handler` (a worker's `execute`)."""
        self._handler = handler

    def _deliver(self, job_id: str) -> None:
        if self._handler is None:
            raise RuntimeError("no job handler for this queue: start workers with `ssts worker`")
        self._handler(uuid.UUID(job_id))

    @property
    def kind(self) -> str:
        return "redis" if self.settings.queue_url else "sqlite"

    def enqueue(self, job_id: uuid.UUID) -> None:
        self._task(str(job_id))

    def pending(self) -> int:
        return int(self.huey.pending_count())

    def check(self) -> None:
        """Raise if the queue's storage does not answer (readiness)."""
        self.huey.pending_count()

    def close(self) -> None:
        try:
            self.huey.storage.close()
        except Exception:  # closing is best effort: the process is ending
            log.debug("closing the queue storage failed", exc_info=True)

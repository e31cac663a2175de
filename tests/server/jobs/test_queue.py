"""The queue on its real storage: a delivered job id reaches the handler of its own queue."""

from __future__ import annotations

import uuid
from pathlib import Path

import pytest

from server.config import Settings
from server.jobs.queue import JobQueue


def _queue(data_dir: Path, name: str) -> JobQueue:
    return JobQueue(Settings(data_dir=data_dir, queue_name=name))


def _deliver_next(queue: JobQueue) -> None:
    task = queue.huey.dequeue()
    assert task is not None, "nothing was queued"
    queue.huey.execute(task)


def test_two_queues_in_one_process_keep_their_own_handlers(tmp_path: Path) -> None:
    """Two services in one process (two apps, a test's servers): stopping one's worker must not
    take the other's jobs away, nor hand them to the wrong service's runtime."""
    first, second = _queue(tmp_path / "a", "first"), _queue(tmp_path / "b", "second")
    got: dict[str, list[uuid.UUID]] = {"first": [], "second": []}
    first.set_handler(got["first"].append)
    second.set_handler(got["second"].append)
    second.set_handler(None)  # the second service's worker stops

    job = uuid.uuid4()
    first.enqueue(job)
    _deliver_next(first)
    assert got == {"first": [job], "second": []}
    first.close()
    second.close()


def test_a_queue_without_a_handler_says_how_to_start_one(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    queue = _queue(tmp_path, "orphan")
    queue.enqueue(uuid.uuid4())
    _deliver_next(queue)  # Huey logs a task's exception; it does not raise it
    assert "no job handler for this queue: start workers with `ssts worker`" in caplog.text
    queue.close()

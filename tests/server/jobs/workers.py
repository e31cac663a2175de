"""Real worker processes for the queue tests: `python -m server worker` with the test app's settings."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from server.config import Settings

from ..testclient import TestClient

# Small, fast engine work: a few frames, one search iteration, one epoch.
CALIBRATE: dict[str, Any] = {"frames": "0-4", "iterations": 1, "refine": False}
# The fast profile refines each label with GrabCut first (seconds per job); the lifecycle
# tests that need a training phase long enough to act on take it, the others skip it.
TRAIN_WITH_GRABCUT_LABELS: dict[str, Any] = {"epochs": 1}
TRAIN: dict[str, Any] = {**TRAIN_WITH_GRABCUT_LABELS, "grabcut_labels": False}
SEGMENT: dict[str, Any] = {"frames": "0-4"}
# One search iteration from the surgery's guess lands beside the tool and may be judged failed,
# which would stop a pipeline before training: these tests are about the lifecycle, so it goes on.
PIPELINE: dict[str, Any] = {
    "calibrate": CALIBRATE, "train": TRAIN, "segment": SEGMENT, "on_failed_calibration": "continue",
}
FINISHED = ("succeeded", "failed", "cancelled")


def settings_env(settings: Settings) -> dict[str, str]:
    """The environment that makes `Settings()` equal `settings` in a child process."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("SSTS_")}
    for name, value in settings.model_dump().items():
        if isinstance(value, list):  # comma-separated, as the list settings read them
            env[f"SSTS_{name.upper()}"] = ",".join(str(item) for item in value)
        elif value is not None:
            env[f"SSTS_{name.upper()}"] = str(value).lower() if isinstance(value, bool) else str(value)
    return env


@contextmanager
def worker_process(settings: Settings, log: Path, workers: int = 1) -> Iterator[subprocess.Popen[bytes]]:
    """`ssts worker --workers N` running until the block ends (then it and its children are killed)."""
    with log.open("ab") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "server", "worker", "--workers", str(workers)],
            env=settings_env(settings),
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    try:
        yield process
    finally:
        with suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=30)


def wait_for(
    client: TestClient,
    job_id: str,
    headers: dict[str, str],
    until: Callable[[dict[str, Any]], bool] = lambda job: job["status"] in FINISHED,
    timeout: float = 120.0,
    log: Path | None = None,
) -> dict[str, Any]:
    """Poll GET /v1/jobs/{id} until `until(job)` holds."""
    deadline = time.monotonic() + timeout
    while True:
        response = client.get(f"/v1/jobs/{job_id}", headers=headers)
        assert response.status_code == 200, response.text
        job: dict[str, Any] = response.json()
        if until(job):
            return job
        if time.monotonic() > deadline:
            tail = log.read_text()[-3000:] if log is not None and log.exists() else ""
            raise AssertionError(f"job {job_id} still {job['status']} after {timeout} s: {job}\n{tail}")
        time.sleep(0.1)


def worker_pid(job: dict[str, Any]) -> int:
    """The process id in the job's `worker` (`host:pid:thread`)."""
    return int(job["worker"].split(":")[1])

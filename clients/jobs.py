"""`client.jobs`: queue calibrate, train, segment, pipeline and retrain jobs, follow and cancel them."""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TaskProgressColumn, TextColumn, TimeElapsedColumn

from ._http import Transport
from .errors import JobFailed, JobTimeout
from .models import Job

KINDS = ("calibrate", "train", "segment", "pipeline", "retrain")


class Jobs:
    def __init__(self, transport: Transport) -> None:
        self._t = transport

    def create(self, surgery_id: str, kind: str, params: Mapping[str, Any] | None = None) -> Job:
        """Queue a job of `kind` (calibrate, train, segment, pipeline, retrain) with its params (docs/api.md)."""
        body = {"kind": kind, "params": dict(params or {})}
        return Job.from_json(self._t.json("POST", f"/v1/surgeries/{surgery_id}/jobs", json=body))

    def get(self, job_id: str) -> Job:
        return Job.from_json(self._t.json("GET", f"/v1/jobs/{job_id}"))

    def list(self, surgery_id: str, *, page_size: int = 100) -> Iterator[Job]:
        """The surgery's jobs, newest first, fetched a page at a time."""
        offset = 0
        while True:
            page = self._t.json(
                "GET", f"/v1/surgeries/{surgery_id}/jobs", params={"limit": page_size, "offset": offset}
            )
            items = page["items"]
            for item in items:
                yield Job.from_json(item)
            offset += len(items)
            if not items or offset >= int(page["total"]):
                return

    def cancel(self, job_id: str) -> Job:
        """Cancel a job: a queued one at once, a running one at its next progress step."""
        return Job.from_json(self._t.json("POST", f"/v1/jobs/{job_id}/cancel"))

    def wait(
        self,
        job_id: str,
        progress: bool = True,
        timeout: float | None = None,
        poll_s: float = 1.0,
        *,
        console: Console | None = None,
    ) -> Job:
        """Poll the job until it ends and return it, showing a progress bar (phase and message)
        on stderr, or on `console`, unless `progress` is False.

        Raises:
            JobFailed: the job failed (the message is the job's error) or was cancelled.
            JobTimeout: it had not ended after `timeout` seconds.
        """
        deadline = None if timeout is None else time.monotonic() + timeout
        bar = _Bar(console or Console(stderr=True)) if progress else None
        try:
            while True:
                job = self.get(job_id)
                if bar is not None:
                    bar.show(job)
                if job.finished:
                    break
                if deadline is not None and time.monotonic() >= deadline:
                    raise JobTimeout(job, timeout or 0.0)
                pause = poll_s if deadline is None else max(0.0, min(poll_s, deadline - time.monotonic()))
                time.sleep(pause)
        finally:
            if bar is not None:
                bar.stop()
        if job.status != "succeeded":
            raise JobFailed(job)
        return job


class _Bar:
    """A rich progress bar of one job: `pipeline [train] ━━━━━━  41% epoch 3/60, loss 0.41 0:00:12`."""

    def __init__(self, console: Console) -> None:
        self._progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TaskProgressColumn(),
            TextColumn("{task.fields[message]}", markup=False),
            TimeElapsedColumn(),
            console=console,
            transient=False,
        )
        self._task: Any = None

    def show(self, job: Job) -> None:
        description = escape(f"{job.kind} [{job.phase}]" if job.phase else job.kind)  # "[...]" is markup
        message = job.message or job.status
        if job.finished and job.status != "succeeded":
            message = f"{job.status}: {job.error.message if job.error else message}"
        if self._task is None:
            self._progress.start()
            self._task = self._progress.add_task(description, total=1.0, message=message)
        self._progress.update(self._task, completed=job.progress, description=description, message=message)

    def stop(self) -> None:
        if self._task is not None:
            self._progress.stop()

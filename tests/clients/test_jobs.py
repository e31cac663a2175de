"""client.jobs: create, get, list, cancel and wait, with jobs run by the server's worker."""

from __future__ import annotations

import io
import re

import pytest
from rich.console import Console

from clients import ApiError, Client, JobFailed, JobTimeout

from ..server.jobs.workers import CALIBRATE
from .conftest import PipelineRun


def test_wait_returns_the_finished_job_with_its_results(pipeline: PipelineRun) -> None:
    job = pipeline.job
    assert job.status == "succeeded" and job.finished and job.progress == 1.0
    assert set(job.result or {}) >= {"calibration_id", "model_id", "segmentation_id"}
    assert job.params["calibrate"]["frames"] == "0-4" and job.error is None
    assert job.finished_at is not None and job.started_at is not None and job.finished_at >= job.started_at


def test_wait_shows_a_progress_bar_with_the_phase(pipeline: PipelineRun) -> None:
    screen = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", pipeline.progress_output)  # the terminal's escapes
    assert "pipeline [" in screen and "100%" in screen
    assert any(f"[{phase}]" in screen for phase in ("calibrate", "train", "segment"))


def test_wait_raises_for_a_failed_job_with_its_error(pipeline: PipelineRun, pipeline_client: Client) -> None:
    with pytest.raises(JobFailed) as caught:
        pipeline_client.jobs.wait(pipeline.failed_job_id, progress=False, poll_s=0.2, timeout=300)
    error = caught.value
    assert error.job.status == "failed" and error.job.error is not None
    assert "video or joint log was removed" in error.job.error.message
    assert str(error) == f"job {error.job.id} (calibrate) failed: {' '.join(error.job.error.message.split())}"


def test_wait_raises_for_a_cancelled_job(pipeline: PipelineRun, pipeline_client: Client) -> None:
    screen = io.StringIO()
    with pytest.raises(JobFailed, match="was cancelled") as caught:
        pipeline_client.jobs.wait(pipeline.cancelled_job_id, console=Console(file=screen, width=120))
    assert caught.value.job.status == "cancelled" and "cancelled" in screen.getvalue()


def test_get_list_and_cancel_of_a_finished_job(pipeline: PipelineRun, pipeline_client: Client) -> None:
    assert pipeline_client.jobs.get(pipeline.job.id).raw == pipeline.job.raw
    listed = [j.id for j in pipeline_client.jobs.list(pipeline.surgery_id, page_size=1)]
    assert listed == [pipeline.cancelled_job_id, pipeline.job.id]  # newest first, across pages
    with pytest.raises(ApiError) as caught:
        pipeline_client.jobs.cancel(pipeline.job.id)
    assert caught.value.status == 409 and caught.value.slug == "job-already-finished"


def test_wait_times_out_then_the_job_is_cancelled(client: Client, uploaded: str) -> None:
    job = client.jobs.create(uploaded, "calibrate", CALIBRATE)
    assert job.status == "queued" and job.kind == "calibrate"
    with pytest.raises(JobTimeout, match="still") as caught:
        client.jobs.wait(job.id, progress=False, timeout=0)
    assert caught.value.job.id == job.id and isinstance(caught.value, TimeoutError)
    cancelled = client.jobs.cancel(job.id)
    assert cancelled.status == "cancelled" or cancelled.cancel_requested
    with pytest.raises(JobFailed):
        client.jobs.wait(job.id, progress=False, poll_s=0.2, timeout=300)


def test_bad_params_and_missing_inputs(client: Client, surgery_id: str, uploaded: str) -> None:
    with pytest.raises(ApiError) as caught:
        client.jobs.create(uploaded, "calibrate", {"iterations": -1})
    assert caught.value.status == 422 and caught.value.slug == "job-params-invalid"
    assert any("iterations" in e["field"] for e in caught.value.extra["errors"])
    with pytest.raises(ApiError) as caught:
        client.jobs.create(uploaded, "train")
    assert caught.value.status == 409 and caught.value.slug == "job-input-missing"
    with pytest.raises(ApiError) as caught:
        client.jobs.get("e42d865d-a879-43e3-8d77-f5057965661f")
    assert caught.value.slug == "job-not-found"

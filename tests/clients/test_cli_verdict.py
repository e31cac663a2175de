"""`ssts-client jobs get`: a job's calibration verdict, in a line a person reads, with where to look."""

from __future__ import annotations

import pytest

from .conftest import LiveServer, PipelineRun
from .test_cli import Cli


@pytest.fixture
def pipeline_cli(capsys: pytest.CaptureFixture[str], server: LiveServer, pipeline: PipelineRun) -> Cli:
    return Cli(capsys, server.url, pipeline.token)


def test_a_jobs_output_says_its_calibrations_verdict(pipeline_cli: Cli, pipeline: PipelineRun) -> None:
    raw = pipeline_cli.json("jobs", "get", pipeline.job.id)
    quality = raw["result"]["calibration_quality"]
    assert quality["verdict"] in ("ok", "doubtful", "failed")
    status, out, _ = pipeline_cli("jobs", "get", pipeline.job.id)
    assert status == 0
    (line,) = [line for line in out.splitlines() if line.startswith("calibration verdict: ")]
    assert line.startswith(f"calibration verdict: {quality['verdict']}")
    for reason in quality["reasons"]:
        assert reason in line
    overview = f"/v1/surgeries/{pipeline.surgery_id}/calibrations/{raw['result']['calibration_id']}/overview.png"
    assert (overview in line) == (quality["verdict"] != "ok")
    assert "calibration_quality" not in out  # not the raw dict

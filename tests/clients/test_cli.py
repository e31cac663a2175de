"""`ssts-client`: each command against the real server; --json output parses; errors are one
`error: ...` line on stderr with exit status 1 (server) or 2 (command line, local file)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from clients.cli import run
from clients.labelstudio import label_config, token_kind
from ssts_engine.synth import SyntheticSurgeryFiles

from ..server.jobs.workers import CALIBRATE
from .conftest import LiveServer, PipelineRun
from .labelstudio_server import LabelStudioServer
from .test_labelstudio import arm_labels


class Cli:
    """`ssts-client --url URL --token TOKEN ARGS...` in this process, its output captured."""

    def __init__(self, capsys: pytest.CaptureFixture[str], url: str, token: str | None) -> None:
        self.capsys, self.url, self.token = capsys, url, token

    def __call__(self, *args: str) -> tuple[int, str, str]:
        self.capsys.readouterr()
        prefix = ["--url", self.url] + (["--token", self.token] if self.token else [])
        status = run([*prefix, *args])
        captured = self.capsys.readouterr()
        return status, captured.out, captured.err

    def json(self, *args: str) -> Any:
        status, out, err = self(*args, "--json")
        assert status == 0, err
        return json.loads(out)


@pytest.fixture
def cli(capsys: pytest.CaptureFixture[str], server: LiveServer, token: str) -> Cli:
    return Cli(capsys, server.url, token)


@pytest.fixture
def pipeline_cli(capsys: pytest.CaptureFixture[str], server: LiveServer, pipeline: PipelineRun) -> Cli:
    return Cli(capsys, server.url, pipeline.token)


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


@pytest.mark.slow
def test_create_upload_and_run_a_job(
    cli: Cli, synthetic: SyntheticSurgeryFiles, tmp_path: Path
) -> None:
    status, out, err = cli("surgeries", "create", str(synthetic.surgery))
    assert status == 0 and "created surgery" in err
    surgery_id = out.strip()  # the id alone on stdout, for ID=$(...)
    assert len(surgery_id) == 36

    status, out, err = cli("upload-video", surgery_id, str(synthetic.video))
    assert status == 0 and "30 frames" in err and out == ""
    upload = cli.json("surgeries", "upload-joints", surgery_id, str(synthetic.joints))
    assert upload["kind"] == "joints" and upload["filename"] == synthetic.joints.name

    surgery = cli.json("surgeries", "get", surgery_id)
    assert surgery["id"] == surgery_id and surgery["video"]["info"]["frame_count"] == 30
    status, out, _ = cli("surgeries", "get", surgery_id)
    assert f"id: {surgery_id}" in out and "30 frames" in out
    assert [s["id"] for s in cli.json("surgeries", "list")] == [surgery_id]
    status, out, _ = cli("surgeries", "list")
    assert status == 0 and surgery_id in out

    params = tmp_path / "params.json"
    params.write_text(json.dumps(CALIBRATE))
    job = cli.json("jobs", "create", surgery_id, "calibrate", "--params", f"@{params}", "--wait", "--poll", "0.2")
    assert job["status"] == "succeeded" and job["result"]["calibration_id"]
    status, out, err = cli("jobs", "wait", job["id"])
    assert status == 0, err
    assert "status: succeeded" in out and f"calibration_id: {job['result']['calibration_id']}" in out
    assert "calibrate" in err and "100%" in err  # the progress bar, on stderr
    assert cli.json("calibrations", "latest", surgery_id)["job_id"] == job["id"]
    status, out, _ = cli("calibrations", "latest", surgery_id)
    assert "T_cam_robot:" in out
    assert [c["version"] for c in cli.json("calibrations", "list", surgery_id)] == [1]
    status, out, err = cli("jobs", "create", surgery_id, "segment")  # no model yet
    assert status == 1 and out == "" and "job-input" not in err and one_error_line(err)

    assert cli.json("surgeries", "delete", surgery_id) == {"deleted": surgery_id}
    assert cli.json("surgeries", "list") == []


def test_json_on_every_command_parses(
    pipeline_cli: Cli, pipeline: PipelineRun, tmp_path: Path
) -> None:
    sid, job_id = pipeline.surgery_id, pipeline.job.id
    assert pipeline_cli.json("surgeries", "get", sid)["id"] == sid
    assert sid in [s["id"] for s in pipeline_cli.json("surgeries", "list")]
    assert pipeline_cli.json("jobs", "get", job_id)["status"] == "succeeded"
    assert pipeline_cli.json("jobs", "wait", job_id)["id"] == job_id
    assert job_id in [j["id"] for j in pipeline_cli.json("jobs", "list", sid)]
    assert pipeline_cli.json("calibrations", "latest", sid)["id"] == pipeline.job.result["calibration_id"]  # type: ignore[index]
    assert len(pipeline_cli.json("calibrations", "list", sid)) == 1
    (model,) = pipeline_cli.json("models", "list", sid)
    checkpoint = pipeline_cli.json("models", "download", sid, "--out", str(tmp_path / "m.safetensors"))
    assert checkpoint["bytes"] == model["checkpoint_bytes"] == (tmp_path / "m.safetensors").stat().st_size
    again = pipeline_cli.json("models", "download", sid, "--model", model["id"], "-o", str(tmp_path / "n.st"))
    assert again["bytes"] == checkpoint["bytes"]
    assert pipeline_cli.json("segmentations", "list", sid)[0]["frame_count"] == 5
    for fmt in ("png-zip", "coco", "labelstudio", "cvat"):
        written = pipeline_cli.json("masks", "download", sid, "--format", fmt, "--out", str(tmp_path / fmt))
        assert written == {"path": str(tmp_path / fmt), "bytes": (tmp_path / fmt).stat().st_size, "format": fmt}
    coco = json.loads((tmp_path / "coco").read_text())
    assert coco["images"][0]["id"] == 0
    subset = pipeline_cli.json("masks", "download", sid, "-f", "coco", "-o", str(tmp_path / "c2"), "--frames", "2,4")
    assert [i["id"] for i in json.loads(Path(subset["path"]).read_text())["images"]] == [2, 4]
    assert pipeline_cli.json("frames", "download", sid, "2", "--out", str(tmp_path / "f.jpg"))["frame"] == 2
    assert "signature=" in pipeline_cli.json("frames", "link", sid, "2")["image"]
    plain = pipeline_cli.json("masks", "download", sid, "-f", "labelstudio", "-o", str(tmp_path / "p"), "--links=plain")
    assert "?" not in json.loads(Path(plain["path"]).read_text())[0]["data"]["image"]
    assert pipeline_cli.json("cvat", "export", sid, "--out", str(tmp_path / "c.zip"))["bytes"] > 0
    assert pipeline_cli.json("health")["status"] == "ok"
    status, out, err = pipeline_cli("jobs", "cancel", job_id, "--json")
    assert status == 1 and out == "" and "already" in one_error_line(err)


@pytest.mark.slow
def test_labelstudio_push(
    pipeline_cli: Cli,
    pipeline: PipelineRun,
    labelstudio: LabelStudioServer,
    description: dict[str, Any],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Against the session's real Label Studio: --json with a legacy token, text with a PAT from
    the environment, a re-push, Label Studio's refusal in one line, a bad --public-url."""
    sid = pipeline.surgery_id
    account = ("--ls-url", labelstudio.url, "--ls-token", labelstudio.legacy_token)
    status, out, _ = pipeline_cli("labelstudio", "create-project", sid, *account, "--title", "op-07")
    assert status == 0 and out.strip().isdigit()
    project = out.strip()
    with labelstudio.api() as api:
        made = api.get(f"/api/projects/{project}").json()
    assert made["title"] == "op-07" and made["label_config"] == label_config(arm_labels(description))
    legacy = (*account, "--project", project)
    pushed = pipeline_cli.json("labelstudio", "push", sid, *legacy, "--frames", "0-1")
    assert (pushed["task_count"], pushed["created"], pushed["prediction_count"]) == (2, 2, 2)
    monkeypatch.setenv("LABEL_STUDIO_URL", labelstudio.url)
    monkeypatch.setenv("LABEL_STUDIO_API_KEY", labelstudio.pat)
    assert token_kind(labelstudio.pat) == "pat"
    status, _, err = pipeline_cli("labelstudio", "push", sid, "--project", project)
    assert status == 0 and f"pushed 5 tasks into Label Studio project {project}: 3 created, 2 updated, 5 pre" in err
    assert len(labelstudio.tasks(int(project))) == 5
    status, _, err = pipeline_cli("labelstudio", "push", sid, "--project", project, "--ls-token", "bad")
    assert status == 1 and "Invalid token" in one_error_line(err)
    status, _, err = pipeline_cli("labelstudio", "push", sid, "--project", project, "--public-url", "ssts.example")
    assert status == 2 and "--public-url" in one_error_line(err)


def test_cvat_export_in_text(pipeline_cli: Cli, pipeline: PipelineRun, tmp_path: Path) -> None:
    status, _, err = pipeline_cli("cvat", "export", pipeline.surgery_id, "--out", str(tmp_path / "a.xml"))
    assert status == 0 and "wrote" in err and (tmp_path / "a.xml").read_bytes().startswith(b"<")


def test_bad_token_is_one_error_line_and_status_1(capsys: pytest.CaptureFixture[str], server: LiveServer) -> None:
    status, out, err = Cli(capsys, server.url, "ssts_wrong")("surgeries", "list", "--json")
    assert status == 1 and out == ""
    assert one_error_line(err) == "error: the bearer token is not known; create one with `ssts token create --org NAME`"
    status, out, err = Cli(capsys, server.url, None)("surgeries", "list")
    assert status == 1 and "token" in one_error_line(err)


def test_a_non_video_upload_prints_the_servers_detail(
    cli: Cli, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]
) -> None:
    surgery_id = cli.json("surgeries", "create", str(synthetic.surgery))["id"]
    status, out, err = cli("surgeries", "upload-video", surgery_id, str(synthetic.joints))
    assert status == 1 and out == ""
    line = one_error_line(err)
    assert "decode" in line or "video" in line


def test_a_failed_job_exits_1_with_its_error(pipeline_cli: Cli, pipeline: PipelineRun) -> None:
    status, out, err = pipeline_cli("jobs", "wait", pipeline.failed_job_id, "--no-progress")
    assert status == 1 and out == ""
    assert "failed: " in one_error_line(err) and "video or joint log was removed" in err
    status, _, err = pipeline_cli("jobs", "wait", pipeline.cancelled_job_id, "--json")
    assert status == 1 and "was cancelled" in one_error_line(err)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["surgeries", "get"], "Missing argument"),
        (["masks", "download", "x", "--format", "voc", "--out", "o"], "voc"),
        (["jobs", "create", "x", "calibrate", "--params", "{oops"], "--params is not JSON"),
        (["jobs", "create", "x", "calibrate", "--params", "[1]"], "must be a JSON object"),
        (["jobs", "create", "x", "calibrate", "--params", "@/nonexistent/p.json"], "cannot read --params file"),
        (["jobs", "create", "x", "explode"], "explode"),
        (["surgeries", "create", "/nonexistent/s.json"], "no surgery description file"),
        (["upload-joints", "x", "/nonexistent/j.csv"], "no file /nonexistent/j.csv"),
        (["nonsense"], "No such command"),
    ],
)
def test_usage_and_input_errors_exit_2(cli: Cli, args: list[str], message: str) -> None:
    status, out, err = cli(*args)
    assert status == 2 and out == ""
    assert message in one_error_line(err)


def test_unreachable_server_names_the_url(capsys: pytest.CaptureFixture[str]) -> None:
    status, _, err = Cli(capsys, "http://127.0.0.1:9", "t")("health")
    assert status == 1 and "http://127.0.0.1:9" in one_error_line(err)


def test_the_program_with_its_environment(server: LiveServer, token: str, tmp_path: Path) -> None:
    """The real entry point in a process of its own: SSTS_URL / SSTS_TOKEN, stdout, exit status."""
    env = {**os.environ, "SSTS_URL": server.url, "SSTS_TOKEN": token}
    done = subprocess.run(
        [sys.executable, "-m", "clients.cli", "surgeries", "list", "--json"],
        env=env, capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout) == []
    env["SSTS_TOKEN"] = "ssts_wrong"
    done = subprocess.run(
        [sys.executable, "-m", "clients.cli", "surgeries", "list"], env=env, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 1 and done.stdout == ""
    assert done.stderr.strip().splitlines() == [
        "error: the bearer token is not known; create one with `ssts token create --org NAME`"
    ]

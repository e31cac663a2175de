"""Client: surgeries, uploads, paging, results and errors, against the real server."""

from __future__ import annotations

import hashlib
import json
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import httpx
import pytest

from clients import ApiError, Client, ClientError, ConnectionFailed
from ssts_engine.synth import SyntheticSurgeryFiles

from .conftest import LiveServer, PipelineRun
from .stubs import Reply, StubServer


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_create_get_list_delete(client: Client, description: dict[str, Any], tmp_path: Path) -> None:
    from_dict = client.surgeries.create(description)
    path = tmp_path / "surgery.json"
    path.write_text(json.dumps(description))
    from_file = client.surgeries.create(path)
    assert from_dict.name == from_file.name == description["name"]
    assert from_dict.description == description and from_dict.video is None

    got = client.surgeries.get(from_file.id)
    assert got.id == from_file.id and got.description == description
    assert got.created_at is not None and got.created_at.tzinfo is not None
    assert [s.id for s in client.surgeries.list()] == [from_file.id, from_dict.id]  # newest first

    client.surgeries.delete(from_dict.id)
    with pytest.raises(ApiError) as caught:
        client.surgeries.get(from_dict.id)
    assert caught.value.status == 404 and caught.value.slug == "surgery-not-found"
    assert [s.id for s in client.surgeries.list()] == [from_file.id]


def test_list_iterates_every_page(client: Client, description: dict[str, Any]) -> None:
    made = [client.surgeries.create(description).id for _ in range(5)]
    assert [s.id for s in client.surgeries.list(page_size=2)] == made[::-1]


def test_uploads_stream_the_files_whole(client: Client, surgery_id: str, synthetic: SyntheticSurgeryFiles) -> None:
    video = client.surgeries.upload_video(surgery_id, synthetic.video)
    joints = client.surgeries.upload_joints(surgery_id, synthetic.joints)
    # The stored bytes are the file's: its size and SHA-256, computed here independently.
    assert (video.size_bytes, video.sha256) == (synthetic.video.stat().st_size, sha256(synthetic.video))
    assert (joints.size_bytes, joints.sha256) == (synthetic.joints.stat().st_size, sha256(synthetic.joints))
    assert video.filename == synthetic.video.name and video.content_type == "video/mp4"
    assert video.info["frame_count"] == 30 and joints.info["clock"] in ("time_s", "frame")
    surgery = client.surgeries.get(surgery_id)
    assert surgery.video is not None and surgery.video.sha256 == video.sha256
    assert surgery.joints is not None and surgery.joints.id == joints.id


def test_upload_is_a_stream_with_a_content_length(tmp_path: Path) -> None:
    """What goes on the wire: one multipart `file` part holding the bytes, a Content-Length, no chunking."""
    data = bytes(range(256)) * 9000  # 2.3 MB: several pieces of the client's 1 MiB reads
    path = tmp_path / 'odd "name".mp4'
    path.write_bytes(data)
    upload = {"id": "u", "kind": "video", "size_bytes": len(data), "sha256": "", "info": {}}

    with StubServer(lambda request: Reply.json(200, upload)) as stub, Client(stub.url, "t") as c:
        c.surgeries.upload_video("s1", path)
    (request,) = stub.requests
    assert request.method == "PUT" and request.path == "/v1/surgeries/s1/video"
    assert request.headers["authorization"] == "Bearer t"
    assert "transfer-encoding" not in request.headers
    assert int(request.headers["content-length"]) == len(request.body)
    boundary = request.headers["content-type"].split("boundary=")[1].encode()
    head, rest = request.body.split(b"\r\n\r\n", 1)
    assert head.startswith(b"--" + boundary) and b'name="file"; filename="odd %22name%22.mp4"' in head
    assert rest == data + b"\r\n--" + boundary + b"--\r\n"


def test_fps_is_sent_with_the_upload(client: Client, surgery_id: str, synthetic: SyntheticSurgeryFiles) -> None:
    """`fps` is for frame archives: the server refuses it with a real video, which shows it arrived."""
    with pytest.raises(ApiError) as caught:
        client.surgeries.upload_video(surgery_id, synthetic.video, fps=25)
    assert caught.value.status == 422 and "fps" in caught.value.detail


def test_upload_of_a_missing_file_sends_nothing(client: Client, surgery_id: str, tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no file"):
        client.surgeries.upload_video(surgery_id, tmp_path / "missing.mp4")
    assert client.surgeries.get(surgery_id).video is None


def test_upload_of_a_non_video_surfaces_the_servers_detail(
    client: Client, surgery_id: str, synthetic: SyntheticSurgeryFiles
) -> None:
    with pytest.raises(ApiError) as caught:
        client.surgeries.upload_video(surgery_id, synthetic.joints)  # a CSV
    error = caught.value
    assert error.status == 422 and error.type == "/problems/video-unreadable"
    assert error.title and error.detail and str(error) == " ".join(error.detail.split())
    assert error.method == "PUT" and error.url.endswith(f"/v1/surgeries/{surgery_id}/video")
    assert client.surgeries.get(surgery_id).video is None


def test_invalid_description_carries_the_problems_extra_members(
    client: Client, description: dict[str, Any]
) -> None:
    broken = {**description, "camera": {k: v for k, v in description["camera"].items() if k != "fx"}}
    with pytest.raises(ApiError) as caught:
        client.surgeries.create(broken)
    assert caught.value.status == 422 and caught.value.slug == "surgery-description-invalid"
    assert caught.value.extra["field"] == "camera.fx"
    assert "camera.fx" in caught.value.detail


def test_missing_description_file(client: Client, tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no surgery description file"):
        client.surgeries.create(tmp_path / "nope.json")


def test_bad_token_is_a_401_problem(server: LiveServer) -> None:
    with Client(server.url, "ssts_not-a-token") as c, pytest.raises(ApiError) as caught:
        list(c.surgeries.list())
    assert caught.value.status == 401 and caught.value.type == "/problems/token-invalid"
    with Client(server.url) as c, pytest.raises(ApiError) as caught:
        c.surgeries.get("e42d865d-a879-43e3-8d77-f5057965661f")
    assert caught.value.status == 401 and caught.value.slug == "token-missing"


def test_another_organisations_surgery_is_not_found(server: LiveServer, client: Client, surgery_id: str) -> None:
    with Client(server.url, server.token()) as other, pytest.raises(ApiError) as caught:
        other.surgeries.get(surgery_id)
    assert caught.value.status == 404


def test_invalid_request_lists_each_bad_parameter(client: Client) -> None:
    with pytest.raises(ApiError) as caught:
        client.surgeries.get("not-a-uuid")
    assert caught.value.status == 422 and caught.value.slug == "invalid-request"
    assert caught.value.extra["errors"][0]["field"] == "path.surgery_id"


def test_connection_refused_names_the_url() -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    url = f"http://127.0.0.1:{port}"
    with Client(url, "t", retries=0) as c, pytest.raises(ConnectionFailed) as caught:
        c.surgeries.get("x")
    assert url in str(caught.value) and "SSTS_URL" in str(caught.value)


def test_a_non_problem_error_answer_still_is_an_api_error() -> None:
    """A proxy's HTML 502 (retried for a GET, then given up on)."""
    with StubServer(lambda r: Reply(502, b"<html>Bad gateway</html>", "text/html")) as stub:
        with Client(stub.url, "t", retries=1) as c, pytest.raises(ApiError) as caught:
            c.surgeries.get("x")
        assert len(stub.requests) == 2
    assert caught.value.status == 502 and caught.value.type == "about:blank"
    assert "Bad gateway" in caught.value.detail and stub.url in caught.value.detail


def test_a_post_is_never_repeated() -> None:
    with StubServer(lambda r: Reply(503, b"busy", "text/plain")) as stub:
        with Client(stub.url, "t", retries=3) as c, pytest.raises(ApiError):
            c.jobs.create("s", "calibrate")
        assert len(stub.requests) == 1


def test_client_closes_its_http_client_but_not_one_it_was_given(server: LiveServer) -> None:
    with Client(server.url) as c:
        assert c.health()["status"] == "ok"
    assert c._transport._http.is_closed
    given = httpx.Client()
    with Client(server.url, http_client=given) as c:
        c.health()
    assert not given.is_closed
    given.close()


@pytest.mark.slow
def test_results_of_the_pipeline(pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path) -> None:
    result = pipeline.job.result or {}
    calibrations = pipeline_client.calibrations.list(pipeline.surgery_id)
    latest = pipeline_client.calibrations.latest(pipeline.surgery_id)
    assert latest is not None and [c.id for c in calibrations] == [latest.id] == [result["calibration_id"]]
    assert len(latest.T_cam_robot) == 4 and all(len(row) == 4 for row in latest.T_cam_robot)
    assert latest.T_cam_robot[3] == [0.0, 0.0, 0.0, 1.0] and latest.frames == [0, 1, 2, 3, 4]
    assert "trace" in pipeline_client.calibrations.trace(pipeline.surgery_id, latest.id)

    (model,) = pipeline_client.models.list(pipeline.surgery_id)
    assert model.id == result["model_id"] and model.calibration_id == latest.id
    assert pipeline_client.models.get(pipeline.surgery_id, model.id) == model
    checkpoint = pipeline_client.models.download_checkpoint(pipeline.surgery_id, tmp_path / "model.safetensors")
    direct = httpx.get(
        f"{pipeline_client.base_url}/v1/surgeries/{pipeline.surgery_id}/models/{model.id}/checkpoint",
        headers={"Authorization": f"Bearer {pipeline.token}"},
    )
    assert checkpoint.read_bytes() == direct.content and len(direct.content) == model.checkpoint_bytes

    (segmentation,) = pipeline_client.segmentations.list(pipeline.surgery_id)
    assert segmentation.id == result["segmentation_id"] and segmentation.model_id == model.id
    assert segmentation.frame_count == 5


def test_a_surgery_without_results(client: Client, uploaded: str, tmp_path: Path) -> None:
    assert client.calibrations.latest(uploaded) is None and client.calibrations.list(uploaded) == []
    assert client.models.list(uploaded) == [] and client.segmentations.list(uploaded) == []
    with pytest.raises(ClientError, match="no trained model"):
        client.models.download_checkpoint(uploaded, tmp_path / "m.safetensors")
    assert list(tmp_path.iterdir()) == []


def test_the_client_runs_without_the_server_stack() -> None:
    """What import-linter checks statically, at run time: importing every client module and
    running the CLI loads no server, engine, torch, numpy, OpenCV, SQLAlchemy or FastAPI."""
    code = """
import sys
FORBIDDEN = {"server", "ssts_engine", "torch", "numpy", "cv2", "sqlalchemy", "fastapi", "starlette"}
class Block:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in FORBIDDEN:
            raise ImportError(f"the client imported {name}")
sys.meta_path.insert(0, Block())
import clients, clients.cli, clients.cvat, clients.labelstudio
sys.exit(clients.cli.run(["--help"]))
"""
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "ssts-client" in done.stdout


def test_an_upload_over_the_servers_limit_is_its_413(client: Client, surgery_id: str, tmp_path: Path) -> None:
    big = tmp_path / "big.mp4"
    with big.open("wb") as f:
        f.truncate(64 * 1024 * 1024)  # sparse: 64 MB over the test server's 4 MiB limit
    with pytest.raises(ApiError) as caught:
        client.surgeries.upload_video(surgery_id, big)
    assert caught.value.status == 413 and caught.value.slug == "upload-too-large"
    assert caught.value.extra["limit_bytes"] == 4 * 1024 * 1024


def test_an_answer_that_is_not_json_is_a_clear_error() -> None:
    """--url pointing at some other web server."""
    with (
        StubServer(lambda r: Reply(200, b"<html>hello</html>", "text/html")) as stub,
        Client(stub.url, "t") as c,
        pytest.raises(ClientError, match=r"is not JSON; is http://127\.0\.0\.1:\d+ an SSTS server"),
    ):
        c.surgeries.get("x")

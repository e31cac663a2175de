"""Uploading a surgery's video and joint log: streamed, checked, and refused without leaving anything.

Each refusal checks the status, the problem type, what the detail tells the user, and
that no upload row and no stored (or staging) file remains.
"""

import hashlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from sqlalchemy import select

from server.app import create_app
from server.config import Settings
from server.db.engine import transaction
from server.runtime import Runtime
from server.storage import LocalStorage
from server.surgeries.models import Upload
from server.surgeries.service import frame_timestamps
from ssts_engine.io import probe_video, write_video
from ssts_engine.synth import SyntheticSurgeryFiles

from ..helpers import Inputs, assert_problem, stored_files, upload_count
from ..testclient import TestClient

Headers = dict[str, str]


def video_url(surgery_id: str) -> str:
    return f"/v1/surgeries/{surgery_id}/video"


def joints_url(surgery_id: str) -> str:
    return f"/v1/surgeries/{surgery_id}/joints"


def assert_nothing_left(runtime: Runtime, storage: LocalStorage, keep: int = 0) -> None:
    assert upload_count(runtime) == keep
    if keep == 0:
        assert stored_files(storage) == []
    assert not any(name.startswith(".staging/") and name.endswith(".part") for name in stored_files(storage))


@pytest.fixture(scope="session")
def faststart_video(tmp_path_factory: pytest.TempPathFactory, synthetic: SyntheticSurgeryFiles) -> bytes:
    """A 12-frame H.264 MP4 with its index first, at the camera's size: cut short, it still opens."""
    path = tmp_path_factory.mktemp("video") / "grey.mp4"
    rng = np.random.default_rng(0)
    write_video(path, (rng.integers(0, 255, (570, 760, 3), dtype=np.uint8) for _ in range(12)), fps=25)
    return path.read_bytes()


class TestVideo:
    def test_raw_body(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        inputs: Inputs,
        synthetic: SyntheticSurgeryFiles,
    ) -> None:
        response = client.put(
            video_url(surgery_id), content=inputs.video, headers={**auth, "content-type": "video/mp4"}
        )
        assert response.status_code == 200, response.text
        body = response.json()
        probe = probe_video(synthetic.video)
        assert body["kind"] == "video"
        assert body["info"] == {
            "frame_count": probe.frame_count,
            "fps": probe.fps,
            "width": 760,
            "height": 570,
            "first_time_s": 0.0,
            "last_time_s": pytest.approx(float(probe.timestamps[-1])),
            "source": "video",
            "archive": None,
        }
        assert body["info"]["frame_count"] == 30
        assert body["size_bytes"] == len(inputs.video)
        assert body["content_type"] == "video/mp4"
        assert body["sha256"] == hashlib.sha256(inputs.video).hexdigest()
        key = f"sha256/{body['sha256'][:2]}/{body['sha256'][2:]}"
        assert storage.read_bytes(key) == inputs.video
        with transaction(runtime.sessions) as session:
            upload = session.scalars(select(Upload)).one()
            np.testing.assert_array_equal(frame_timestamps(storage, upload), probe.timestamps)
        assert client.get(f"/v1/surgeries/{surgery_id}", headers=auth).json()["video"] == body
        assert len(stored_files(storage)) == 2  # the video and its timestamps; no staging file

    def test_multipart_file_field(
        self, client: TestClient, auth: Headers, surgery_id: str, inputs: Inputs, storage: LocalStorage
    ) -> None:
        files = {"file": ("../../etc/op video.mp4", inputs.video, "video/mp4")}
        response = client.put(video_url(surgery_id), files=files, data={"note": "ignored"}, headers=auth)
        assert response.status_code == 200, response.text
        body = response.json()
        # The client's file name is kept for information only, without its folders; never used as a path.
        assert body["filename"] == "op video.mp4"
        assert body["content_type"] == "video/mp4"
        assert body["size_bytes"] == len(inputs.video)
        assert all(name.startswith("sha256/") for name in stored_files(storage) if not name.startswith(".staging"))

    def test_streamed_in_chunks_without_a_length(self, client: TestClient, auth: Headers, surgery_id: str,
                                                 inputs: Inputs) -> None:
        def pieces() -> Iterator[bytes]:
            for start in range(0, len(inputs.video), 64 * 1024):
                yield inputs.video[start : start + 64 * 1024]

        response = client.put(video_url(surgery_id), content=pieces(), headers=auth)
        assert response.status_code == 200, response.text
        assert response.json()["size_bytes"] == len(inputs.video)

    def test_replacing_keeps_one_video(
        self, client: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers, surgery_id: str,
        inputs: Inputs, faststart_video: bytes,
    ) -> None:
        first = client.put(video_url(surgery_id), content=faststart_video, headers=auth).json()
        second = client.put(video_url(surgery_id), content=inputs.video, headers=auth).json()
        assert first["id"] != second["id"] and first["sha256"] != second["sha256"]
        assert upload_count(runtime) == 1
        assert len(stored_files(storage)) == 2  # the first video and its timestamps were released
        assert client.get(f"/v1/surgeries/{surgery_id}", headers=auth).json()["video"]["id"] == second["id"]

    @pytest.mark.parametrize(
        ("make", "says"),
        [
            (lambda v, f: b"this is not a video\n" * 500, "cannot open as a video"),
            (lambda v, f: v[: len(v) // 2], "cannot open as a video"),  # index at the end: gone
            (lambda v, f: f[: len(f) * 2 // 3], "truncated"),  # index first: opens, then ends early
            (lambda v, f: cv2.imencode(".png", np.zeros((570, 760, 3), np.uint8))[1].tobytes(), "a still image"),
        ],
        ids=["not-a-video", "truncated", "truncated-faststart", "still-image"],
    )
    def test_unreadable_video_is_refused(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        inputs: Inputs,
        faststart_video: bytes,
        make: Callable[[bytes, bytes], bytes],
        says: str,
    ) -> None:
        data = make(inputs.video, faststart_video)
        response = client.put(video_url(surgery_id), content=data, headers=auth)
        body = assert_problem(response, 422, "video-unreadable", "the upload is not a readable video", says)
        assert ".staging" not in body["detail"] and "upload-" not in body["detail"]  # no server paths
        assert body["size_bytes"] == len(data)
        assert_nothing_left(runtime, storage)

    def test_video_of_another_size_than_the_camera(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        description: dict[str, Any],
        inputs: Inputs,
    ) -> None:
        camera = {**description["camera"], "width": 640, "cx": 320.0}
        sid = client.post("/v1/surgeries", json={**description, "camera": camera}, headers=auth).json()["id"]
        response = client.put(video_url(sid), content=inputs.video, headers=auth)
        assert_problem(response, 422, "video-camera-mismatch", "760x570", "640x570", "camera.width")
        assert_nothing_left(runtime, storage)

    def test_empty_body(
        self, client: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers, surgery_id: str
    ) -> None:
        assert_problem(client.put(video_url(surgery_id), content=b"", headers=auth), 422, "upload-empty", "empty")
        assert_nothing_left(runtime, storage)

    def test_unknown_surgery(self, client: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers,
                             inputs: Inputs) -> None:
        url = video_url("22222222-2222-4222-8222-222222222222")
        assert_problem(client.put(url, content=inputs.video, headers=auth), 404, "surgery-not-found")
        assert_nothing_left(runtime, storage)

    @pytest.mark.parametrize(
        ("body", "says"),
        [
            (b'--B\r\nContent-Disposition: form-data; name="note"\r\n\r\nhello\r\n--B--\r\n', "no 'file' field"),
            (
                b'--B\r\nContent-Disposition: form-data; name="file"; filename="a"\r\n\r\nxx\r\n'
                b'--B\r\nContent-Disposition: form-data; name="file"; filename="b"\r\n\r\nyy\r\n--B--\r\n',
                "2 'file' fields",
            ),
            (b'--B\r\nContent-Disposition: form-data; name="file"; filename="v.mp4"\r\n\r\n' + b"x" * 5000,
             "closing boundary"),
        ],
        ids=["no-file-field", "two-file-fields", "cut-short"],
    )
    def test_bad_multipart(
        self, client: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers, surgery_id: str,
        body: bytes, says: str,
    ) -> None:
        headers = {**auth, "content-type": "multipart/form-data; boundary=B"}
        assert_problem(client.put(video_url(surgery_id), content=body, headers=headers), 400, "multipart-invalid", says)
        assert_nothing_left(runtime, storage)

    def test_delete_video(
        self, client: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers, surgery_id: str,
        inputs: Inputs,
    ) -> None:
        assert client.put(video_url(surgery_id), content=inputs.video, headers=auth).status_code == 200
        assert client.delete(video_url(surgery_id), headers=auth).status_code == 204
        assert_nothing_left(runtime, storage)
        assert client.get(f"/v1/surgeries/{surgery_id}", headers=auth).json()["video"] is None
        assert_problem(client.delete(video_url(surgery_id), headers=auth), 404, "upload-not-found", "no video")


class TestSizeLimit:
    @pytest.fixture
    def small(self, client: TestClient, settings: Settings) -> Iterator[TestClient]:
        """The same database and storage, served with limits of 1000 bytes."""
        limited = settings.model_copy(update={"max_upload_bytes": 1000, "max_joint_log_bytes": 1000})
        with TestClient(create_app(limited)) as small_client:
            yield small_client

    def test_declared_length_over_the_limit(
        self, small: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers, surgery_id: str,
        inputs: Inputs,
    ) -> None:
        body = assert_problem(
            small.put(video_url(surgery_id), content=inputs.video, headers=auth),
            413, "upload-too-large", "limit of 1000 bytes", f"{len(inputs.video)} bytes declared",
        )
        assert body["limit_bytes"] == 1000
        assert_nothing_left(runtime, storage)

    def test_stream_over_the_limit(
        self, small: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers, surgery_id: str,
        inputs: Inputs,
    ) -> None:
        chunks = (inputs.video[i : i + 400] for i in range(0, 4000, 400))  # no Content-Length
        response = small.put(video_url(surgery_id), content=chunks, headers=auth)
        assert_problem(response, 413, "upload-too-large", "limit of 1000 bytes")
        assert_nothing_left(runtime, storage)

    def test_multipart_over_the_limit(
        self, small: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers, surgery_id: str,
        inputs: Inputs,
    ) -> None:
        response = small.put(joints_url(surgery_id), files={"file": ("j.csv", inputs.joints)}, headers=auth)
        assert_problem(response, 413, "upload-too-large", "joint log", "limit of 1000 bytes")
        assert_nothing_left(runtime, storage)


def _csv(header: str, rows: list[str]) -> bytes:
    return ("\n".join([header, *rows]) + "\n").encode()


def _drop_column(header: str, rows: list[str], name: str) -> bytes:
    j = header.split(",").index(name)
    keep = lambda line: ",".join(c for i, c in enumerate(line.split(",")) if i != j)  # noqa: E731
    return _csv(keep(header), [keep(r) for r in rows])


def _set_cell(header: str, rows: list[str], row: int, name: str, value: str) -> bytes:
    j = header.split(",").index(name)
    cells = rows[row].split(",")
    cells[j] = value
    return _csv(header, [*rows[:row], ",".join(cells), *rows[row + 1 :]])


JOINT_LOG_ERRORS: list[Any] = [
    pytest.param(lambda h, r: b"\n\n\n", "joint log is empty", id="blank-lines"),
    pytest.param(lambda h, r: _csv(h, []), "header but no data rows", id="header-only"),
    pytest.param(
        lambda h, r: _set_cell(h, r, 2, "left.bending", "nan"),
        "row 3 (line 4), column 'left.bending': value nan is not a finite number",
        id="nan",
    ),
    pytest.param(
        lambda h, r: _set_cell(h, r, 4, "left.rotation", "abc"), "column 'left.rotation': value 'abc' is not a number",
        id="not-a-number",
    ),
    pytest.param(
        lambda h, r: _csv(h, [r[0], r[2], r[1], *r[3:]]), "column 'time_s' must be strictly increasing: row 3",
        id="non-monotonic",
    ),
    pytest.param(
        lambda h, r: _drop_column(h, r, "left.bending"),
        "joint log column 'left.bending' missing; found: time_s, left.rotation, left.insertion, left.grip",
        id="missing-column",
    ),
    pytest.param(lambda h, r: _csv(h.replace("time_s", "t"), r), "needs a clock column", id="no-clock"),
    pytest.param(lambda h, r: b"\xff\xfe" + _csv(h, r), "not UTF-8", id="not-utf8"),
    pytest.param(
        lambda h, r: _set_cell(h, r, 3, "left.grip", "x" * 5_000_000),
        "joint log line 5 has more than 65536 characters",
        id="5-MB-field",
    ),
]


class TestJointLog:
    def test_raw_body(
        self, client: TestClient, storage: LocalStorage, auth: Headers, surgery_id: str, inputs: Inputs
    ) -> None:
        headers = {**auth, "content-type": "text/csv"}
        response = client.put(joints_url(surgery_id), content=inputs.joints, headers=headers)
        assert response.status_code == 200, response.text
        body = response.json()
        _, rows = inputs.joint_rows()
        assert body["kind"] == "joints"
        assert body["info"] == {
            "clock": "time_s",
            "rows": len(rows),
            "first": float(rows[0].split(",")[0]),
            "last": float(rows[-1].split(",")[0]),
            "columns": ["left.rotation", "left.insertion", "left.bending"],
        }
        assert storage.read_bytes(f"sha256/{body['sha256'][:2]}/{body['sha256'][2:]}") == inputs.joints

    def test_after_the_video_it_must_cover_it(
        self, client: TestClient, auth: Headers, surgery_id: str, inputs: Inputs
    ) -> None:
        assert client.put(video_url(surgery_id), content=inputs.video, headers=auth).status_code == 200
        assert client.put(joints_url(surgery_id), content=inputs.joints, headers=auth).status_code == 200

    def test_replacing_releases_the_old_file(
        self, client: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers, surgery_id: str,
        inputs: Inputs,
    ) -> None:
        header, rows = inputs.joint_rows()
        assert client.put(joints_url(surgery_id), content=inputs.joints, headers=auth).status_code == 200
        shorter = _csv(header, rows[:-5])
        body = client.put(joints_url(surgery_id), content=shorter, headers=auth).json()
        assert body["info"]["rows"] == len(rows) - 5
        assert upload_count(runtime) == 1
        assert stored_files(storage) == [f"sha256/{body['sha256'][:2]}/{body['sha256'][2:]}"]

    @pytest.mark.parametrize(("make", "says"), JOINT_LOG_ERRORS)
    def test_invalid_joint_log_is_refused(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        inputs: Inputs,
        make: Callable[[str, list[str]], bytes],
        says: str,
    ) -> None:
        header, rows = inputs.joint_rows()
        response = client.put(joints_url(surgery_id), content=make(header, rows), headers=auth)
        assert_problem(response, 422, "joint-log-invalid", says)
        assert_nothing_left(runtime, storage)

    def test_empty_body(
        self, client: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers, surgery_id: str
    ) -> None:
        response = client.put(joints_url(surgery_id), content=b"", headers=auth)
        assert_problem(response, 422, "upload-empty", "the request body is empty", "joint log")
        assert_nothing_left(runtime, storage)

    @pytest.mark.parametrize(
        ("keep", "says"),
        [
            (lambda t: t <= 0.5, "the joint log spans time_s -0.400-0.4"),
            (lambda t: t >= 0.2, "the joint log spans time_s 0.2"),
        ],
        ids=["ends-early", "starts-late"],
    )
    def test_log_that_does_not_cover_the_video(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        inputs: Inputs,
        keep: Callable[[float], bool],
        says: str,
    ) -> None:
        assert client.put(video_url(surgery_id), content=inputs.video, headers=auth).status_code == 200
        before = stored_files(storage)
        header, rows = inputs.joint_rows()
        partial = _csv(header, [r for r in rows if keep(float(r.split(",")[0]))])
        response = client.put(joints_url(surgery_id), content=partial, headers=auth)
        assert_problem(
            response, 422, "joint-log-does-not-cover-video", says, "frames 0-29 span 0.000-1.160 s", "every frame"
        )
        assert_nothing_left(runtime, storage, keep=1)
        assert stored_files(storage) == before

    def test_frame_clock_log_that_does_not_cover_the_video(
        self, client: TestClient, auth: Headers, surgery_id: str, inputs: Inputs
    ) -> None:
        assert client.put(video_url(surgery_id), content=inputs.video, headers=auth).status_code == 200
        header, rows = inputs.joint_rows()

        def by_frame(count: int) -> bytes:
            numbered = [f"{i}," + r.split(",", 1)[1] for i, r in enumerate(rows[:count])]
            return _csv(header.replace("time_s", "frame"), numbered)

        response = client.put(joints_url(surgery_id), content=by_frame(11), headers=auth)
        assert_problem(response, 422, "joint-log-does-not-cover-video", "spans frames 0-10", "frames 0-29")
        full = by_frame(30)
        assert client.put(joints_url(surgery_id), content=full, headers=auth).json()["info"]["clock"] == "frame"

    def test_video_after_a_log_that_does_not_cover_it(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        inputs: Inputs,
    ) -> None:
        header, rows = inputs.joint_rows()
        short = _csv(header, [r for r in rows if float(r.split(",")[0]) <= 0.5])
        assert client.put(joints_url(surgery_id), content=short, headers=auth).status_code == 200
        before = stored_files(storage)
        response = client.put(video_url(surgery_id), content=inputs.video, headers=auth)
        says = ("spans time_s -0.400-0.4", f"DELETE /v1/surgeries/{surgery_id}/joints")
        assert_problem(response, 409, "video-not-covered-by-joint-log", *says)
        assert_nothing_left(runtime, storage, keep=1)
        assert stored_files(storage) == before
        # What the detail says to do works.
        assert client.delete(joints_url(surgery_id), headers=auth).status_code == 204
        assert client.put(video_url(surgery_id), content=inputs.video, headers=auth).status_code == 200


def test_delete_upload_of_unknown_surgery(client: TestClient, auth: Headers, tmp_path: Path) -> None:
    url = joints_url("33333333-3333-4333-8333-333333333333")
    assert_problem(client.delete(url, headers=auth), 404, "surgery-not-found")

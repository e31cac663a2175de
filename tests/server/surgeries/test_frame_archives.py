"""`PUT /v1/surgeries/{id}/video` with a zip or tar of numbered PNG/JPEG frames.

The archive is stored as a lossless video: PNG frames come back bit for bit from the
stored file, JPEG frames exactly as OpenCV decodes them. Each refusal checks the status,
the problem type, what the detail tells the user, and that nothing is left behind.
"""

from __future__ import annotations

import hashlib
import io as pyio
import tarfile
import zipfile
from collections.abc import Callable, Iterator, Sequence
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
from ssts_engine import io

from ..helpers import Inputs, assert_problem, stored_files, upload_count
from ..testclient import TestClient
from .test_uploads import assert_nothing_left, joints_url, video_url

Headers = dict[str, str]
W, H = 760, 570  # the synthetic surgery's camera


def frame(i: int, w: int = W, h: int = H) -> np.ndarray:
    """RGB frame i: smooth ramps (small files) with a patch of noise of seed i (every value occurs)."""
    image = np.empty((h, w, 3), np.uint8)
    image[..., 0] = np.linspace(0, 255, w, dtype=np.uint8)[None, :]
    image[..., 1] = np.linspace(255, 0, h, dtype=np.uint8)[:, None]
    image[..., 2] = (40 * i) % 256
    image[100:164, 100 + 20 * i : 164 + 20 * i] = np.random.default_rng(i).integers(0, 256, (64, 64, 3))
    return image


def png(rgb: np.ndarray) -> bytes:
    return cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))[1].tobytes()


def jpeg(rgb: np.ndarray) -> bytes:
    return cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes()


def make_zip(members: Sequence[tuple[str, bytes]]) -> bytes:
    buf = pyio.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members:
            z.writestr(name, data)
    return buf.getvalue()


def make_tar(members: Sequence[tuple[str, bytes]], mode: str = "w") -> bytes:
    buf = pyio.BytesIO()
    with tarfile.open(fileobj=buf, mode=mode) as t:  # type: ignore[call-overload]
        for name, data in members:
            info = tarfile.TarInfo(name)
            info.size = len(data)
            t.addfile(info, pyio.BytesIO(data))
    return buf.getvalue()


@pytest.fixture(scope="module")
def pngs() -> list[bytes]:
    return [png(frame(i)) for i in range(4)]


@pytest.fixture(scope="module")
def png_zip(pngs: list[bytes]) -> bytes:
    """Frames 0-3 as frames/frame_0001.png ... frame_0004.png, in reverse archive order."""
    return make_zip([(f"frames/frame_{i + 1:04d}.png", data) for i, data in reversed(list(enumerate(pngs)))])


def stored_video(storage: LocalStorage, body: dict[str, Any]) -> list[np.ndarray]:
    key = f"sha256/{body['sha256'][:2]}/{body['sha256'][2:]}"
    return [image for _, image in io.iter_frames(storage.path_of(key))]


class TestAccepted:
    def test_zip_of_pngs_round_trips_bit_exactly(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        png_zip: bytes,
    ) -> None:
        files = {"file": ("op frames.zip", png_zip, "application/zip")}
        response = client.put(video_url(surgery_id), files=files, headers=auth)
        assert response.status_code == 200, response.text
        body = response.json()
        assert body["info"] == {
            "frame_count": 4,
            "fps": 25.0,
            "width": W,
            "height": H,
            "first_time_s": 0.0,
            "last_time_s": pytest.approx(0.12),
            "source": "frame-archive",
            "archive": {
                "format": "zip",
                "size_bytes": len(png_zip),
                "skipped": 0,
                "first_name": "frames/frame_0001.png",
                "last_name": "frames/frame_0004.png",
                "first_number": 1,
                "last_number": 4,
                "missing_numbers": 0,
            },
        }
        # What is stored is the lossless video, and it says so; the client's name is kept for information.
        assert body["content_type"] == "video/x-matroska"
        assert body["filename"] == "op frames.zip"
        key = f"sha256/{body['sha256'][:2]}/{body['sha256'][2:]}"
        stored = storage.read_bytes(key)
        assert body["size_bytes"] == len(stored) and body["sha256"] == hashlib.sha256(stored).hexdigest()
        for i, image in enumerate(stored_video(storage, body)):
            np.testing.assert_array_equal(image, frame(i))
        with transaction(runtime.sessions) as session:
            upload = session.scalars(select(Upload)).one()
            np.testing.assert_allclose(frame_timestamps(storage, upload), np.arange(4) / 25, atol=1e-9)
        assert len(stored_files(storage)) == 2  # the video and its timestamps: no archive, no staging file
        assert client.get(f"/v1/surgeries/{surgery_id}", headers=auth).json()["video"] == body

    def test_frame_jpegs_are_served_from_the_stored_video(
        self, client: TestClient, auth: Headers, surgery_id: str, png_zip: bytes
    ) -> None:
        assert client.put(video_url(surgery_id), content=png_zip, headers=auth).status_code == 200
        response = client.get(f"/v1/surgeries/{surgery_id}/frames/2.jpg", headers=auth)
        assert response.status_code == 200, response.text
        assert response.headers["content-type"] == "image/jpeg"
        served = cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
        assert served.shape == (H, W, 3)
        assert np.abs(served.astype(int) - frame(2)).mean() < 3  # JPEG is lossy; frame 2, not another

    def test_tar_of_jpegs_ordered_by_number_at_the_given_fps(
        self, client: TestClient, runtime: Runtime, storage: LocalStorage, auth: Headers, surgery_id: str
    ) -> None:
        jpegs = {n: jpeg(frame(k)) for k, n in enumerate((1, 2, 10))}
        archive = make_tar([("10.jpg", jpegs[10]), ("2.jpg", jpegs[2]), ("1.jpg", jpegs[1])])
        response = client.put(f"{video_url(surgery_id)}?fps=10", content=archive, headers=auth)
        assert response.status_code == 200, response.text
        body = response.json()
        assert (body["info"]["frame_count"], body["info"]["fps"], body["info"]["last_time_s"]) == (3, 10.0, 0.2)
        archive_info = body["info"]["archive"]
        assert (archive_info["format"], archive_info["first_name"], archive_info["last_name"]) == (
            "tar",
            "1.jpg",
            "10.jpg",
        )
        assert archive_info["missing_numbers"] == 7  # 3-9: the frames are 0, 1, 2 all the same
        for image, n in zip(stored_video(storage, body), (1, 2, 10), strict=True):
            reference = cv2.imdecode(np.frombuffer(jpegs[n], np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
            np.testing.assert_array_equal(image, reference)
        with transaction(runtime.sessions) as session:
            upload = session.scalars(select(Upload)).one()
            np.testing.assert_allclose(frame_timestamps(storage, upload), [0.0, 0.1, 0.2], atol=1e-9)

    def test_gzipped_tar(
        self, client: TestClient, storage: LocalStorage, auth: Headers, surgery_id: str, pngs: list[bytes]
    ) -> None:
        archive = make_tar([(f"{i}.png", data) for i, data in enumerate(pngs[:2])], mode="w:gz")
        response = client.put(video_url(surgery_id), content=archive, headers=auth)
        assert response.status_code == 200, response.text
        assert response.json()["info"]["archive"]["format"] == "tar.gz"
        np.testing.assert_array_equal(stored_video(storage, response.json())[1], frame(1))

    def test_zip_slip_names_are_read_not_written(
        self,
        client: TestClient,
        storage: LocalStorage,
        settings: Settings,
        auth: Headers,
        surgery_id: str,
        pngs: list[bytes],
    ) -> None:
        names = ["../../escaped_0.png", "../../../../../../tmp/escaped_1.png"]
        archive = make_zip(list(zip(names, pngs, strict=False)))
        response = client.put(video_url(surgery_id), content=archive, headers=auth)
        assert response.status_code == 200, response.text
        assert response.json()["info"]["archive"]["first_name"] == names[0]
        assert not (storage.staging_dir / names[0]).resolve().exists()
        assert not (storage.staging_dir / names[1]).resolve().exists()
        assert all(name.startswith("sha256/") for name in stored_files(storage))
        assert not any(p.name.startswith("escaped") for p in settings.data_dir.rglob("*"))

    def test_same_archive_twice_is_stored_once(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        png_zip: bytes,
    ) -> None:
        first = client.put(video_url(surgery_id), content=png_zip, headers=auth).json()
        second = client.put(video_url(surgery_id), content=png_zip, headers=auth).json()
        assert first["id"] != second["id"] and first["sha256"] == second["sha256"]
        assert upload_count(runtime) == 1
        assert len(stored_files(storage)) == 2

    def test_frame_clock_joint_log_covers_it(
        self, client: TestClient, auth: Headers, surgery_id: str, inputs: Inputs, png_zip: bytes
    ) -> None:
        assert client.put(video_url(surgery_id), content=png_zip, headers=auth).status_code == 200
        header, rows = inputs.joint_rows()
        log = (
            "\n".join(
                [header.replace("time_s", "frame"), *(f"{i}," + r.split(",", 1)[1] for i, r in enumerate(rows[:4]))]
            )
            + "\n"
        )
        response = client.put(joints_url(surgery_id), content=log.encode(), headers=auth)
        assert response.status_code == 200, response.text
        assert response.json()["info"]["clock"] == "frame"


def _corrupt(data: bytes) -> bytes:
    bad = bytearray(data)
    bad[len(bad) // 2] ^= 0xFF  # inside IDAT: its CRC no longer matches
    return bytes(bad)


BAD_ARCHIVES: list[Any] = [
    pytest.param(
        lambda p: make_zip([("0001.png", p[0]), ("cover.png", p[1])]),
        ("'cover.png' has no frame number", "e.g. frame_000123.png"),
        "cover.png",
        id="no-number",
    ),
    pytest.param(
        lambda p: make_zip([("left/7.png", p[0]), ("right/007.png", p[1])]),
        ("members 'left/7.png' and 'right/007.png' both have frame number 7",),
        "right/007.png",
        id="duplicate-number",
    ),
    pytest.param(
        lambda p: make_tar([("1.png", p[0]), ("2.txt", b"a note\n")]),
        ("'2.txt' is not a PNG or JPEG image", "remove other files"),
        "2.txt",
        id="not-an-image",
    ),
    pytest.param(
        lambda p: make_zip([("1.png", p[0]), ("2.png", png(frame(1)[:, :-2]))]),
        ("'2.png' is 758x570 pixels", "'1.png' is 760x570", "same size"),
        "2.png",
        id="mixed-sizes",
    ),
    pytest.param(
        lambda p: make_zip([("1.png", p[0]), ("2.png", _corrupt(p[1]))]),
        ("'2.png': the PNG image cannot be decoded", "export the frame again"),
        "2.png",
        id="corrupt-image",
    ),
    pytest.param(lambda p: make_zip([]), ("holds no PNG or JPEG frame",), None, id="empty-zip"),
    pytest.param(lambda p: make_tar([]), ("holds no PNG or JPEG frame",), None, id="empty-tar"),
    pytest.param(
        lambda p: make_zip([("__MACOSX/._1.png", b"\x00\x05"), (".DS_Store", b"Bud1")]),
        ("no PNG or JPEG frame (only 2 folders or hidden and system files)",),
        None,
        id="only-junk",
    ),
    pytest.param(
        lambda p: make_zip([(f"{i}.png", d) for i, d in enumerate(p)])[:-40],
        ("the zip archive cannot be read", "cut short"),
        None,
        id="cut-short",
    ),
]


class TestRefused:
    @pytest.mark.parametrize(("make", "says", "member"), BAD_ARCHIVES)
    def test_bad_archive(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        pngs: list[bytes],
        make: Callable[[list[bytes]], bytes],
        says: tuple[str, ...],
        member: str | None,
    ) -> None:
        response = client.put(video_url(surgery_id), content=make(pngs), headers=auth)
        body = assert_problem(response, 422, "frame-archive-invalid", "the frame archive cannot be used", *says)
        assert body.get("member") == member
        assert ".staging" not in body["detail"] and "upload-" not in body["detail"]  # no server paths
        assert_nothing_left(runtime, storage)

    def test_frames_of_another_size_than_the_camera(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        description: dict[str, Any],
        png_zip: bytes,
    ) -> None:
        camera = {**description["camera"], "width": 640, "cx": 320.0}
        sid = client.post("/v1/surgeries", json={**description, "camera": camera}, headers=auth).json()["id"]
        response = client.put(video_url(sid), content=png_zip, headers=auth)
        body = assert_problem(
            response,
            422,
            "video-camera-mismatch",
            "frames are 760x570 pixels",
            "'frames/frame_0001.png' and every other",
            "must be 640x570",
            "camera.width",
        )
        assert body["member"] == "frames/frame_0001.png"
        assert_nothing_left(runtime, storage)

    def test_fps_with_a_video(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        inputs: Inputs,
    ) -> None:
        response = client.put(f"{video_url(surgery_id)}?fps=30", content=inputs.video, headers=auth)
        body = assert_problem(response, 422, "invalid-request", "query.fps", "leave fps out")
        assert body["errors"][0]["field"] == "query.fps"
        assert_nothing_left(runtime, storage)

    @pytest.mark.parametrize("fps", ["0", "-1", "1001", "abc"])
    def test_bad_fps(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        png_zip: bytes,
        fps: str,
    ) -> None:
        response = client.put(f"{video_url(surgery_id)}?fps={fps}", content=png_zip, headers=auth)
        assert_problem(response, 422, "invalid-request", "query.fps")
        assert_nothing_left(runtime, storage)

    def test_joint_log_that_does_not_cover_it(
        self,
        client: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        inputs: Inputs,
        png_zip: bytes,
    ) -> None:
        header, rows = inputs.joint_rows()
        log = (
            "\n".join(
                [header.replace("time_s", "frame"), "0," + rows[0].split(",", 1)[1], "2," + rows[1].split(",", 1)[1]]
            )
            + "\n"
        )
        assert client.put(joints_url(surgery_id), content=log.encode(), headers=auth).status_code == 200
        before = stored_files(storage)
        response = client.put(video_url(surgery_id), content=png_zip, headers=auth)
        assert_problem(response, 409, "video-not-covered-by-joint-log", "spans frames 0-2", "frames 0-3")
        assert_nothing_left(runtime, storage, keep=1)
        assert stored_files(storage) == before


class TestLimits:
    @pytest.fixture
    def small(self, client: TestClient, settings: Settings) -> Iterator[TestClient]:
        """The same database and storage, served with an upload limit of 300 kB."""
        with TestClient(create_app(settings.model_copy(update={"max_upload_bytes": 300_000}))) as small_client:
            yield small_client

    def test_archive_that_decodes_past_the_limit(
        self,
        small: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        png_zip: bytes,
    ) -> None:
        assert len(png_zip) < 300_000  # the upload itself is within the limit
        response = small.put(video_url(surgery_id), content=png_zip, headers=auth)
        body = assert_problem(
            response,
            413,
            "upload-too-large",
            "the frame archive is too large",
            f"decode to {4 * W * H * 3} bytes",
            "limit of 4800000",
        )
        assert body["limit_bytes"] == 16 * 300_000
        assert_nothing_left(runtime, storage)

    def test_gzipped_tar_refused_at_the_header_that_passes_the_frames_limit(
        self,
        small: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
        pngs: list[bytes],
    ) -> None:
        """A few kB that unpack to megabytes: refused on the size the member's header declares."""
        bomb = make_tar([("0.png", pngs[0]), ("1.png", pngs[1] + bytes(8_000_000))], mode="w:gz")
        assert len(bomb) < 100_000
        limit = min(4 * 300_000, 32 * len(bomb))  # of the upload limit, and of the archive's own size
        response = small.put(video_url(surgery_id), content=bomb, headers=auth)
        body = assert_problem(
            response,
            413,
            "upload-too-large",
            f"more than {limit} bytes uncompressed (declared up to member '1.png')",
            "the limit for this archive's frames together",
        )
        assert body["limit_bytes"] == limit
        assert_nothing_left(runtime, storage)

    def test_archive_over_the_upload_limit(
        self,
        small: TestClient,
        runtime: Runtime,
        storage: LocalStorage,
        auth: Headers,
        surgery_id: str,
    ) -> None:
        noisy = png(np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8))
        response = small.put(video_url(surgery_id), content=make_zip([("0.png", noisy)]), headers=auth)
        assert_problem(response, 413, "upload-too-large", "limit of 300000 bytes")
        assert_nothing_left(runtime, storage)

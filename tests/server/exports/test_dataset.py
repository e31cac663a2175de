"""The exports that carry the video's frames: `format=dataset` and `GET .../frames.zip`; and
the widths of zero-padded names."""

from __future__ import annotations

import asyncio
import io
import json
import uuid
import zipfile
from typing import Any

import cv2
import numpy as np
import pytest

from server.exports import frames as frame_reading
from server.exports import service, store
from server.exports.archives import StagedFileResponse
from server.exports.labels import index_width
from server.storage import LocalStorage
from ssts_engine import io as engine_io
from ssts_engine.synth import SyntheticSurgeryFiles

from ..helpers import assert_problem
from ..testclient import TestClient
from .conftest import ARM_FRAMES, Segmented

Headers = dict[str, str]


def _get(client: TestClient, url: str, auth: Headers, **params: str) -> Any:
    response = client.get(url, params=params, headers=auth)
    assert response.status_code == 200, response.text
    return response


def _staging_files(storage: LocalStorage) -> list[str]:
    return [f for f in storage.files() if f.startswith(".staging")]


@pytest.mark.parametrize("seek_cost", [frame_reading.SEEK_COST_FRAMES, 0])  # one pass; a seek per frame
def test_dataset_of_two_arms(
    client: TestClient, auth: Headers, two_arms: Any, synthetic: SyntheticSurgeryFiles, storage: LocalStorage,
    monkeypatch: pytest.MonkeyPatch, seek_cost: int,
) -> None:
    monkeypatch.setattr(frame_reading, "SEEK_COST_FRAMES", seek_cost)
    surgery_id, labels, height, width = two_arms
    response = _get(client, f"/v1/surgeries/{surgery_id}/masks", auth, format="dataset")
    assert response.headers["content-type"] == "application/zip" and "content-encoding" not in response.headers
    assert int(response.headers["content-length"]) == len(response.content)
    assert response.headers["content-disposition"].endswith('-dataset.zip"')
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    names = [f"{i:09d}.png" for i in ARM_FRAMES]
    assert sorted(archive.namelist()) == sorted(
        ["labelmap.json", "colormap.json", "frames.json"] + [f"rgb/{n}" for n in names]
        + [f"segmentation/{n}" for n in names]
    )
    assert json.loads(archive.read("labelmap.json")) == {"0": "background", "1": "left", "2": "right"}
    assert json.loads(archive.read("colormap.json")) == {"0": [0, 0, 0], "1": [128, 0, 0], "2": [0, 128, 0]}
    index = json.loads(archive.read("frames.json"))
    assert index["frame_numbering"] == "0-based" and (index["width"], index["height"]) == (width, height)
    assert [f["index"] for f in index["frames"]] == list(ARM_FRAMES)
    video = engine_io.read_frames(synthetic.video, list(ARM_FRAMES))
    for entry, i in zip(index["frames"], ARM_FRAMES, strict=True):
        assert entry["rgb"] == f"rgb/{i:09d}.png" and entry["segmentation"] == f"segmentation/{i:09d}.png"
        rgb = cv2.imdecode(np.frombuffer(archive.read(entry["rgb"]), np.uint8), cv2.IMREAD_UNCHANGED)
        assert rgb.dtype == np.uint8 and rgb.shape == (height, width, 3)
        assert np.array_equal(rgb[..., ::-1], video[i]), i  # lossless: the decoded frame itself
        label = cv2.imdecode(np.frombuffer(archive.read(entry["segmentation"]), np.uint8), cv2.IMREAD_UNCHANGED)
        assert label.dtype == np.uint8 and label.shape == (height, width)
        assert np.array_equal(label, labels[i]), i
    times = [f["timestamp_s"] for f in index["frames"]]
    assert times[0] == 0.0 and times == sorted(times)
    assert _staging_files(storage) == []  # the staging file went with the answer
    assert not any("dataset" in key for key in service.CACHE._bodies)  # never in the body cache


def test_dataset_of_selected_frames_of_a_binary_segmentation(
    client: TestClient, auth: Headers, segmented: Segmented
) -> None:
    response = _get(client, f"/v1/surgeries/{segmented.surgery_id}/masks", auth, format="dataset", frames="5,8,13")
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    assert json.loads(archive.read("labelmap.json")) == {"0": "background", "1": "tool"}
    for i in (5, 8, 13):
        label = cv2.imdecode(np.frombuffer(archive.read(f"segmentation/{i:09d}.png"), np.uint8), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(label, segmented.masks[i].astype(np.uint8)), i
    assert sorted(n for n in archive.namelist() if n.startswith("rgb/")) == [f"rgb/{i:09d}.png" for i in (5, 8, 13)]


def test_dataset_without_a_video_is_409(
    client: TestClient, auth: Headers, segmented: Segmented, storage: LocalStorage
) -> None:
    assert client.delete(f"/v1/surgeries/{segmented.surgery_id}/video", headers=auth).status_code == 204
    response = client.get(f"/v1/surgeries/{segmented.surgery_id}/masks", params={"format": "dataset"}, headers=auth)
    assert_problem(response, 409, "video-missing", "PUT /v1/surgeries/")
    assert _staging_files(storage) == []


def test_a_staged_answer_is_discarded_when_the_client_goes(storage: LocalStorage) -> None:
    staged = storage.stage()
    staged.write(b"x" * 3_000_000)
    response = StagedFileResponse(staged, media_type="application/zip", headers={})
    assert response.headers["content-length"] == "3000000"

    async def send(message: dict[str, Any]) -> None:
        if message["type"] == "http.response.body":
            raise OSError("connection reset")

    async def receive() -> dict[str, Any]:
        await asyncio.sleep(10)
        return {"type": "http.disconnect"}

    with pytest.raises(OSError, match="connection reset"):
        asyncio.run(response({"type": "http", "asgi": {"spec_version": "2.0"}}, receive, send))
    assert _staging_files(storage) == []


@pytest.mark.parametrize(("frames", "expected"), [(None, list(range(30))), ("3-5", [3, 4, 5]), ("29,0", [0, 29])])
def test_frames_zip(
    client: TestClient, auth: Headers, video_surgery: str, synthetic: SyntheticSurgeryFiles, frames: str | None,
    expected: list[int],
) -> None:
    params = {} if frames is None else {"frames": frames}
    response = _get(client, f"/v1/surgeries/{video_surgery}/frames.zip", auth, **params)
    assert response.headers["content-type"] == "application/zip"
    assert response.headers["content-disposition"] == f'attachment; filename="surgery-{video_surgery}-frames.zip"'
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    assert archive.namelist() == [f"frame_{i:06d}.jpg" for i in expected]
    video = engine_io.read_frames(synthetic.video, expected)
    for i in expected:
        jpg = cv2.imdecode(np.frombuffer(archive.read(f"frame_{i:06d}.jpg"), np.uint8), cv2.IMREAD_COLOR)
        error = np.abs(jpg[..., ::-1].astype(np.float64) - video[i]).mean()
        assert jpg.shape == video[i].shape and error < 4.0, (i, error)  # JPEG at quality 90
        if i + 1 in video:
            assert np.abs(jpg[..., ::-1].astype(np.float64) - video[i + 1]).mean() > error  # not a neighbour


def test_frames_zip_refuses(
    client: TestClient, auth: Headers, other_auth: Headers, video_surgery: str, description: dict[str, Any]
) -> None:
    url = f"/v1/surgeries/{video_surgery}/frames.zip"
    assert client.get(url).status_code == 401
    assert_problem(client.get(url, headers=other_auth), 404, "surgery-not-found")
    assert_problem(client.get(url, params={"frames": "0-30"}, headers=auth), 400, "frame-selection-invalid", "0-29")
    without_video = client.post("/v1/surgeries", json=description, headers=auth).json()["id"]
    missing = client.get(f"/v1/surgeries/{without_video}/frames.zip", headers=auth)
    assert_problem(missing, 409, "video-missing", "PUT /v1/surgeries/")


@pytest.mark.parametrize(
    ("frame_count", "at_least", "width"),
    [(0, 5, 5), (1, 5, 5), (100_000, 5, 5), (100_001, 5, 6), (1_000_000, 6, 6), (1_000_001, 6, 7),
     (10**9, 9, 9), (10**9 + 1, 9, 10)],
)
def test_index_width_sorts_every_frame(frame_count: int, at_least: int, width: int) -> None:
    assert index_width(frame_count, at_least) == width
    last = max(frame_count - 1, 0)
    assert len(f"{last:0{width}d}") == width


def test_png_zip_names_widen_with_the_video() -> None:
    mask = np.zeros((4, 6), bool)
    mask[1:3, 2:5] = True
    png = cv2.imencode(".png", mask.astype(np.uint8) * 255)[1].tobytes()
    frames = {i: store.encode_frame(i, png, [mask], 0.5, i / 25) for i in (7, 123_456)}
    enc = store.SegmentationEncodings(uuid.uuid4(), 1, None, 6, 4, ("tool",), frames)

    def names(frame_count: int) -> list[str]:
        rendering = service.Rendering(enc, sorted(frames), uuid.uuid4(), "", None, frame_count)
        render = service.FORMATS["png-zip"].render
        assert render is not None
        body = render(rendering)
        return sorted(zipfile.ZipFile(io.BytesIO(body)).namelist())

    assert names(123_457) == ["000007.png", "123456.png", "frames.json"]
    assert names(1_000_001) == ["0000007.png", "0123456.png", "frames.json"]
    assert names(99_999) == ["00007.png", "123456.png", "frames.json"]  # 5 digits, as before

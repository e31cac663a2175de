"""Corrections through HTTP: stored per frame and versioned, listed, deleted, flagged, refused
whole; automatic retraining; the frames worth correcting next."""

from __future__ import annotations

import copy
import io
import json
import uuid
import zipfile
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from server.calibrations.models import Calibration
from server.calibrations.repository import CalibrationRepository
from server.corrections.models import Correction
from server.db.engine import transaction
from server.jobs.models import Job
from server.runtime import Runtime
from server.segmentations.models import Segmentation, SegmentationMask
from server.segmentations.repository import SegmentationRepository
from server.storage import LocalStorage
from ssts_engine.io import decode_png, encode_png
from ssts_engine.synth import SyntheticSurgeryFiles

from ..helpers import Inputs, assert_problem, stored_files
from ..testclient import TestClient

Headers = dict[str, str]


def png_zip(maps: dict[int, NDArray[np.uint8]]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for frame, labels in maps.items():
            archive.writestr(f"{frame:06d}.png", encode_png(labels))
    return buffer.getvalue()


def frame_size(client: TestClient, auth: Headers, surgery_id: str) -> tuple[int, int]:
    info = client.get(f"/v1/surgeries/{surgery_id}", headers=auth).json()["video"]["info"]
    return int(info["height"]), int(info["width"])


def box(height: int, width: int, value: int = 1, left: int = 10) -> NDArray[np.uint8]:
    labels = np.zeros((height, width), np.uint8)
    labels[height // 3 : height // 2, left : left + width // 5] = value
    return labels


def put(client: TestClient, auth: Headers, surgery_id: str, body: bytes, fmt: str = "png-zip",
        **params: str) -> Any:
    return client.put(f"/v1/surgeries/{surgery_id}/corrections", params={"format": fmt, **params},
                      content=body, headers=auth)


def rows(runtime: Runtime) -> int:
    with transaction(runtime.sessions) as session:
        return session.query(Correction).count()


def test_a_file_is_stored_per_frame_listed_and_read_back(
    client: TestClient, auth: Headers, video_surgery: str
) -> None:
    height, width = frame_size(client, auth, video_surgery)
    maps = {3: box(height, width), 12: box(height, width, left=40)}
    response = put(client, auth, video_surgery, png_zip(maps))
    assert response.status_code == 200, response.text
    stored = response.json()
    assert [c["frame"] for c in stored["stored"]] == [3, 12]
    assert stored["flagged"] == [] and stored["retrain_job_id"] is None
    first = stored["stored"][0]
    assert first["version"] == 1 and first["source"] == "png-zip upload" and not first["flagged"]
    assert [a["pixels"] for a in first["arms"]] == [int(maps[3].sum())]
    assert first["arms"][0]["flag"] is None
    listed = client.get(f"/v1/surgeries/{video_surgery}/corrections", headers=auth).json()["items"]
    assert [c["frame"] for c in listed] == [3, 12]
    mask = client.get(listed[1]["mask_url"], headers=auth)
    assert mask.status_code == 200 and mask.headers["content-type"] == "image/png"
    np.testing.assert_array_equal(decode_png(mask.content), maps[12])


def test_a_new_correction_of_a_frame_is_its_next_version(client: TestClient, auth: Headers, video_surgery: str) -> None:
    height, width = frame_size(client, auth, video_surgery)
    assert put(client, auth, video_surgery, png_zip({5: box(height, width)})).status_code == 200
    again = put(client, auth, video_surgery, png_zip({5: box(height, width, left=60)}), source="cvat task 7")
    assert again.status_code == 200, again.text
    assert again.json()["stored"][0]["version"] == 2
    listed = client.get(f"/v1/surgeries/{video_surgery}/corrections", headers=auth).json()["items"]
    assert len(listed) == 1 and listed[0]["version"] == 2 and listed[0]["source"] == "cvat task 7"
    newest = client.get(listed[0]["mask_url"], headers=auth).content
    np.testing.assert_array_equal(decode_png(newest), box(height, width, left=60))


def test_delete_removes_every_version_of_a_frame_and_its_files(
    client: TestClient, auth: Headers, video_surgery: str, runtime: Runtime, storage: LocalStorage
) -> None:
    height, width = frame_size(client, auth, video_surgery)
    before = set(stored_files(storage))
    put(client, auth, video_surgery, png_zip({5: box(height, width)}))
    put(client, auth, video_surgery, png_zip({5: box(height, width, left=50), 6: box(height, width)}))
    assert rows(runtime) == 3
    response = client.delete(f"/v1/surgeries/{video_surgery}/corrections/5", headers=auth)
    assert response.status_code == 204
    listed = client.get(f"/v1/surgeries/{video_surgery}/corrections", headers=auth).json()["items"]
    assert [c["frame"] for c in listed] == [6]
    assert len(set(stored_files(storage)) - before) == 1  # frame 6's map only
    assert_problem(client.delete(f"/v1/surgeries/{video_surgery}/corrections/5", headers=auth), 404,
                   "correction-not-found", "frame 5")
    assert_problem(client.get(f"/v1/surgeries/{video_surgery}/corrections/5/mask.png", headers=auth), 404,
                   "correction-not-found")


def test_a_refused_file_stores_nothing(
    client: TestClient, auth: Headers, video_surgery: str, runtime: Runtime, storage: LocalStorage
) -> None:
    height, width = frame_size(client, auth, video_surgery)
    before = set(stored_files(storage))
    # Frame 3 is good; frame 9999 is no frame of the 30-frame video: the whole file is refused.
    response = put(client, auth, video_surgery, png_zip({3: box(height, width), 9999: box(height, width)}))
    assert_problem(response, 422, "corrections-unmatched", "9999")
    wrong_size = put(client, auth, video_surgery, png_zip({3: box(height // 2, width)}))
    assert_problem(wrong_size, 422, "corrections-wrong-size")
    unknown = put(client, auth, video_surgery, png_zip({3: box(height, width, value=4)}))
    assert_problem(unknown, 422, "corrections-unknown-labels")
    assert rows(runtime) == 0
    assert set(stored_files(storage)) == before


def test_bad_requests_are_clear_problems(
    client: TestClient, auth: Headers, video_surgery: str, description: dict[str, Any], other_auth: Headers
) -> None:
    body = png_zip({0: np.zeros((4, 4), np.uint8)})
    assert_problem(put(client, auth, video_surgery, body, fmt="yolo"), 400, "corrections-format-unknown", "png-zip")
    assert_problem(put(client, auth, video_surgery, body, labels="no-colon"), 422, "corrections-labels-invalid",
                   "label:arm")
    assert_problem(put(client, auth, video_surgery, b""), 422, "upload-empty")
    assert_problem(put(client, auth, video_surgery, b"not a zip"), 422, "corrections-unreadable")
    assert_problem(put(client, other_auth, video_surgery, body), 404, "surgery-not-found")
    assert_problem(put(client, auth, str(uuid.uuid4()), body), 404, "surgery-not-found")
    no_video = client.post("/v1/surgeries", json=description, headers=auth).json()["id"]
    assert_problem(put(client, auth, no_video, body), 422, "corrections-need-video", "PUT")
    assert_problem(client.get(f"/v1/surgeries/{video_surgery}/corrections", headers=other_auth), 404,
                   "surgery-not-found")


@pytest.fixture
def calibrated_two_arms(
    client: TestClient, auth: Headers, description: dict[str, Any], inputs: Inputs, runtime: Runtime,
    synthetic: SyntheticSurgeryFiles,
) -> tuple[str, int, int]:
    """The synthetic surgery with its joint log and a calibration at its true T."""
    created = client.post("/v1/surgeries", json=description, headers=auth)
    surgery_id = created.json()["id"]
    assert client.put(f"/v1/surgeries/{surgery_id}/video", content=inputs.video, headers=auth).status_code == 200
    assert client.put(f"/v1/surgeries/{surgery_id}/joints", content=inputs.joints, headers=auth).status_code == 200
    T = [list(map(float, row)) for row in json.loads(synthetic.truth.read_text())["T_cam_robot"]]
    with transaction(runtime.sessions) as session:
        repo = CalibrationRepository(session)
        sid = uuid.UUID(surgery_id)
        repo.add_with_labels(
            Calibration(surgery_id=sid, version=repo.next_version(sid), T_cam_robot=T, score=1.0, method="robust",
                        frames=[0], config={}),
            {},
        )
    height, width = frame_size(client, auth, surgery_id)
    return surgery_id, height, width


def test_an_arm_left_empty_where_the_projection_shows_it_is_accepted_and_flagged(
    client: TestClient, auth: Headers, calibrated_two_arms: tuple[str, int, int]
) -> None:
    surgery_id, height, width = calibrated_two_arms
    empty = np.zeros((height, width), np.uint8)
    response = put(client, auth, surgery_id, png_zip({4: empty}))
    assert response.status_code == 200, response.text
    flagged = response.json()["flagged"]
    assert [c["frame"] for c in flagged] == [4]
    assert "projection at T*" in flagged[0]["arms"][0]["flag"]
    listed = client.get(f"/v1/surgeries/{surgery_id}/corrections", headers=auth).json()["items"]
    assert listed[0]["flagged"] is True


def test_auto_retrain_after_queues_one_retrain_job(
    client: TestClient, auth: Headers, calibrated_two_arms: tuple[str, int, int], runtime: Runtime
) -> None:
    surgery_id, height, width = calibrated_two_arms
    patched = client.patch(f"/v1/surgeries/{surgery_id}", json={"auto_retrain_after": 3}, headers=auth)
    assert patched.status_code == 200, patched.text
    assert patched.json()["auto_retrain_after"] == 3 and patched.json()["corrections_pending"] == 0
    first = put(client, auth, surgery_id, png_zip({1: box(height, width), 2: box(height, width)}))
    assert first.json()["retrain_job_id"] is None
    assert client.get(f"/v1/surgeries/{surgery_id}", headers=auth).json()["corrections_pending"] == 2
    second = put(client, auth, surgery_id, png_zip({3: box(height, width)}))
    job_id = second.json()["retrain_job_id"]
    assert job_id is not None
    job = client.get(f"/v1/jobs/{job_id}", headers=auth).json()
    assert job["kind"] == "retrain" and job["status"] == "queued"
    # While it waits, more corrections join it rather than queue another.
    for frame in (4, 5, 6):
        later = put(client, auth, surgery_id, png_zip({frame: box(height, width)}))
    assert later.json()["retrain_job_id"] == job_id
    with transaction(runtime.sessions) as session:
        assert session.query(Job).filter(Job.kind == "retrain").count() == 1
    off = client.patch(f"/v1/surgeries/{surgery_id}", json={"auto_retrain_after": None}, headers=auth)
    assert off.json()["auto_retrain_after"] is None
    assert put(client, auth, surgery_id, png_zip({7: box(height, width)})).json()["retrain_job_id"] is None


@pytest.mark.parametrize("body", [{"auto_retrain_after": 0}, {"auto_retrain_after": "3"}, {"name": "x"}])
def test_bad_settings_are_422(client: TestClient, auth: Headers, surgery_id: str, body: dict[str, Any]) -> None:
    assert client.patch(f"/v1/surgeries/{surgery_id}", json=body, headers=auth).status_code == 422


def _save_doubts(runtime: Runtime, surgery_id: str, doubts: dict[int, dict[str, float] | None]) -> None:
    with transaction(runtime.sessions) as session:
        repo = SegmentationRepository(session)
        sid = uuid.UUID(surgery_id)
        key = runtime.storage.put_bytes(encode_png(np.zeros((4, 4), np.uint8))).key
        repo.add(
            Segmentation(surgery_id=sid, version=repo.next_version(sid), encoding="arms", params={},
                         frame_count=len(doubts)),
            [SegmentationMask(frame_index=i, storage_key=key, score=0.5, doubt=d) for i, d in doubts.items()],
        )


def test_suggested_frames_are_the_most_doubtful_spread_out_and_not_yet_corrected(
    client: TestClient, auth: Headers, video_surgery: str, runtime: Runtime
) -> None:
    height, width = frame_size(client, auth, video_surgery)
    calm = {"uncertainty": 0.01, "disagreement": 0.02}
    doubts: dict[int, dict[str, float] | None] = {i: dict(calm) for i in range(30)}
    for i in (10, 11, 12):
        doubts[i] = {"uncertainty": 0.3, "disagreement": 0.7}  # one bad stretch
    doubts[25] = {"uncertainty": 0.2, "disagreement": 0.5}
    doubts[3] = {"uncertainty": 0.4, "disagreement": 0.9}  # the worst, but corrected below
    _save_doubts(runtime, video_surgery, doubts)
    put(client, auth, video_surgery, png_zip({3: box(height, width)}))
    response = client.get(f"/v1/surgeries/{video_surgery}/suggested-frames", params={"count": 2}, headers=auth)
    assert response.status_code == 200, response.text
    items = response.json()["items"]
    frames = [item["frame"] for item in items]
    assert len(frames) == 2 and 3 not in frames
    assert frames[0] in (10, 11, 12) and frames[1] == 25  # not two neighbours of the bad stretch
    assert items[0]["usefulness"] >= items[1]["usefulness"] and items[0]["reason"]


def test_suggestions_need_a_segmentation_with_doubts(
    client: TestClient, auth: Headers, video_surgery: str, runtime: Runtime
) -> None:
    url = f"/v1/surgeries/{video_surgery}/suggested-frames"
    assert_problem(client.get(url, headers=auth), 422, "suggestions-need-segmentation", "segment")
    _save_doubts(runtime, video_surgery, {0: None, 1: None})
    assert_problem(client.get(url, headers=auth), 422, "suggestions-need-segmentation", "before")
    assert client.get(url, params={"count": 0}, headers=auth).status_code == 422


def test_two_arm_files_map_project_labels_to_arms(
    client: TestClient, auth: Headers, description: dict[str, Any], inputs: Inputs
) -> None:
    doc = copy.deepcopy(description)
    right = copy.deepcopy(doc["robot"]["arms"][0])
    right["name"] = "right"
    right["joints"] = {k: f"right.{k}" for k in right["joints"]}
    doc["robot"]["arms"].append(right)
    surgery_id = client.post("/v1/surgeries", json=doc, headers=auth).json()["id"]
    client.put(f"/v1/surgeries/{surgery_id}/video", content=inputs.video, headers=auth)
    height, width = frame_size(client, auth, surgery_id)
    labels = box(height, width) + box(height, width, value=2, left=width // 2)
    response = put(client, auth, surgery_id, png_zip({2: labels}))
    arms = response.json()["stored"][0]["arms"]
    assert [a["name"] for a in arms] == [doc["robot"]["arms"][0]["name"], "right"]
    assert [a["pixels"] for a in arms] == [int((labels == 1).sum()), int((labels == 2).sum())]

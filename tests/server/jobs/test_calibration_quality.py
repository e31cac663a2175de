"""The verdict on a calibration in the API, its contact sheet, and what a pipeline does with it.

Jobs run on the API's in-process worker with tiny engine work (5 frames, one search
iteration): from the surgery's guess, which lies beside the tool, such a calibration is
judged failed, as it should be.
"""

from __future__ import annotations

import json
import uuid
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np
import pytest
from sqlalchemy import func, select

import ssts_engine.calibration._quality as quality_module
from server.app import create_app
from server.calibrations.models import Calibration
from server.config import Settings
from server.db.engine import transaction
from server.runtime import Runtime
from server.trained_models.models import TrainedModel

from ..databases import POSTGRESQL_ONLY
from ..helpers import assert_problem
from ..testclient import TestClient
from .workers import CALIBRATE, SEGMENT, TRAIN, wait_for

pytestmark = [pytest.mark.slow, POSTGRESQL_ONLY]  # calibrates and runs pipelines

Headers = dict[str, str]
TINY_PIPELINE: dict[str, Any] = {"calibrate": CALIBRATE, "train": TRAIN, "segment": SEGMENT}


@pytest.fixture
def api(settings: Settings) -> Iterator[TestClient]:
    with TestClient(create_app(settings.model_copy(update={"worker_in_process": True}))) as client:
        yield client


def run_job(api: TestClient, surgery_id: str, auth: Headers, kind: str, params: dict[str, Any]) -> dict[str, Any]:
    response = api.post(f"/v1/surgeries/{surgery_id}/jobs", json={"kind": kind, "params": params}, headers=auth)
    assert response.status_code == 202, response.text
    return wait_for(api, response.json()["id"], auth, timeout=300)


def count(runtime: Runtime, model: type[Any]) -> int:
    with transaction(runtime.sessions) as session:
        return session.scalar(select(func.count()).select_from(model)) or 0


def test_a_calibration_carries_its_verdict_and_contact_sheet(api: TestClient, auth: Headers, uploaded: str) -> None:
    job = run_job(api, uploaded, auth, "calibrate", CALIBRATE)
    assert job["status"] == "succeeded", job  # a calibrate job saves its calibration whatever the verdict
    latest = api.get(f"/v1/surgeries/{uploaded}/calibration", headers=auth).json()["latest"]
    quality = latest["quality"]
    assert quality["verdict"] == "failed" and quality["reasons"], quality
    assert set(quality["frames"]) == {"0", "1", "2", "3", "4"}
    assert all(isinstance(v, float) for v in quality["checks"].values())
    assert job["result"]["calibration_quality"] == {"verdict": "failed", "reasons": quality["reasons"]}
    trace = api.get(f"/v1/surgeries/{uploaded}/calibrations/{latest['id']}/trace", headers=auth).json()
    assert trace["quality"]["verdict"] == "failed"

    response = api.get(f"/v1/surgeries/{uploaded}/calibrations/{latest['id']}/overview.png", headers=auth)
    assert response.status_code == 200 and response.headers["content-type"] == "image/png"
    sheet = cv2.imdecode(np.frombuffer(response.content, np.uint8), cv2.IMREAD_COLOR)
    # 5 frames of 760x570 in 3 columns of 320 px thumbnails (240 px high) under the header.
    assert sheet.shape[1] == 3 * (320 + 8) + 8 and sheet.shape[0] > 2 * 240
    green = np.all(sheet == (0, 255, 0), axis=2)  # T*'s outlines (BGR as decoded)
    assert green.sum() > 100


def test_the_contact_sheet_route_refuses_what_it_cannot_show(
    api: TestClient, auth: Headers, uploaded: str, runtime: Runtime
) -> None:
    missing = api.get(f"/v1/surgeries/{uploaded}/calibrations/{uuid.uuid4()}/overview.png", headers=auth)
    assert_problem(missing, 404, "calibration-not-found")
    with transaction(runtime.sessions) as session:  # a calibration saved before contact sheets were kept
        old = Calibration(surgery_id=uuid.UUID(uploaded), version=1, T_cam_robot=np.eye(4).tolist(), score=0.5,
                          method="robust", frames=[0])
        session.add(old)
        session.flush()
        old_id = old.id
    latest = api.get(f"/v1/surgeries/{uploaded}/calibration", headers=auth).json()["latest"]
    assert latest["id"] == str(old_id) and latest["quality"] is None
    response = api.get(f"/v1/surgeries/{uploaded}/calibrations/{old_id}/overview.png", headers=auth)
    assert_problem(response, 404, "calibration-overview-missing", "run a calibrate job")


def test_a_pipeline_stops_before_training_on_a_failed_calibration(
    api: TestClient, auth: Headers, uploaded: str, runtime: Runtime
) -> None:
    job = run_job(api, uploaded, auth, "pipeline", TINY_PIPELINE)
    assert job["status"] == "failed", job
    assert job["phase"] == "calibrate"
    message = job["error"]["message"]
    calibration_id = job["result"]["calibration_id"]
    assert message.startswith("the calibration (version 1, id ") and "failed its checks" in message
    assert f"/v1/surgeries/{uploaded}/calibrations/{calibration_id}/overview.png" in message
    assert "hand_eye_guess" in message and "search_bounds" in message and "train job" in message
    assert job["result"]["calibration_quality"]["verdict"] == "failed"
    assert job["attempts"] == 1  # a refusal: running it again gives the same
    assert count(runtime, TrainedModel) == 0
    # The calibration stays, to be looked at.
    sheet = api.get(f"/v1/surgeries/{uploaded}/calibrations/{calibration_id}/overview.png", headers=auth)
    assert sheet.status_code == 200

    # Told to, it trains on it anyway.
    again = run_job(api, uploaded, auth, "pipeline", {**TINY_PIPELINE, "on_failed_calibration": "continue"})
    assert again["status"] == "succeeded", again
    assert again["result"]["calibration_quality"]["verdict"] == "failed"
    assert count(runtime, TrainedModel) == 1


def test_a_pipeline_goes_on_after_a_doubtful_calibration_and_says_so(
    api: TestClient, auth: Headers, uploaded: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The engine's own checks run; only their verdict is made doubtful, which a tiny calibration
    # cannot be made to earn.
    reason = "another pose that draws something else scored nearly as well"
    monkeypatch.setattr(quality_module, "judge", lambda checks, arms: ("doubtful", (reason,)))
    job = run_job(api, uploaded, auth, "pipeline", TINY_PIPELINE)
    assert job["status"] == "succeeded", job
    assert job["result"]["calibration_quality"] == {"verdict": "doubtful", "reasons": [reason]}
    base = f"/v1/surgeries/{uploaded}"
    coco = json.loads(api.get(f"{base}/masks", params={"format": "coco"}, headers=auth).content)
    assert coco["info"]["calibration_quality"] == {
        "calibration_id": job["result"]["calibration_id"], "version": 1, "verdict": "doubtful", "reasons": [reason],
    }
    cvat = ET.fromstring(api.get(f"{base}/masks", params={"format": "cvat"}, headers=auth).content)
    element = cvat.find("meta/ssts_calibration")
    assert element is not None and element.get("verdict") == "doubtful"
    assert element.get("calibration") == job["result"]["calibration_id"]
    assert [r.text for r in element.findall("reason")] == [reason]


def test_a_described_field_of_view_bounds_the_labels_and_is_kept(
    api: TestClient, auth: Headers, description: dict[str, Any], inputs: Any
) -> None:
    camera = description["camera"]
    circle = {"shape": "circle", "centre_px": [camera["width"] / 2, camera["height"] / 2], "radius_px": 200.0}
    doc = {**description, "camera": {**camera, "field_of_view": circle}}
    created = api.post("/v1/surgeries", json=doc, headers=auth)
    assert created.status_code == 201, created.text
    surgery = created.json()["id"]
    for kind, body in (("video", inputs.video), ("joints", inputs.joints)):
        assert api.put(f"/v1/surgeries/{surgery}/{kind}", content=body, headers=auth).status_code == 200
    job = run_job(api, surgery, auth, "calibrate", CALIBRATE)
    assert job["status"] == "succeeded", job
    latest = api.get(f"/v1/surgeries/{surgery}/calibration", headers=auth).json()["latest"]
    assert latest["field_of_view"] == {**circle, "points_px": None, "source": "given"}
    ys, xs = np.mgrid[0 : camera["height"], 0 : camera["width"]]
    outside = (xs - camera["width"] / 2) ** 2 + (ys - camera["height"] / 2) ** 2 > 200.0**2
    drawn = 0
    for frame in latest["frames"]:
        png = api.get(f"/v1/surgeries/{surgery}/calibrations/{latest['id']}/labels/{frame}.png", headers=auth)
        label = cv2.imdecode(np.frombuffer(png.content, np.uint8), cv2.IMREAD_GRAYSCALE)
        assert not label[outside].any(), frame
        drawn += int(np.count_nonzero(label))
    assert drawn > 0


def test_a_surgery_without_a_field_of_view_calibrates_on_the_whole_frame(
    api: TestClient, auth: Headers, uploaded: str
) -> None:
    run_job(api, uploaded, auth, "calibrate", CALIBRATE)
    latest = api.get(f"/v1/surgeries/{uploaded}/calibration", headers=auth).json()["latest"]
    assert latest["field_of_view"] is None

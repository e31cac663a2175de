"""Jobs with labellers' corrections, run by a real worker process: calibration anchored by them,
training on them, the retrain job that auto_retrain_after queues, the frames to correct next."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from server.config import Settings
from ssts_engine.io import encode_png

from ..databases import POSTGRESQL_ONLY
from ..helpers import Inputs
from ..testclient import TestClient
from .test_workers import post_job
from .workers import CALIBRATE, TRAIN, wait_for, worker_process

pytestmark = [pytest.mark.slow, POSTGRESQL_ONLY]  # runs jobs

Headers = dict[str, str]
CORRECTED = (1, 7)  # frame 1 is a calibration frame (0-4), frame 7 is not


def corrections_zip(height: int, width: int) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for frame in CORRECTED:
            labels = np.zeros((height, width), np.uint8)
            labels[200:320, 100 + 20 * frame : 400 + 20 * frame] = 1
            archive.writestr(f"frame_{frame:06d}.png", encode_png(labels))
    return buffer.getvalue()


def test_corrections_flow_through_calibration_training_and_retraining(
    client: TestClient, auth: Headers, uploaded: str, settings: Settings, tmp_path: Path, inputs: Inputs
) -> None:
    base = f"/v1/surgeries/{uploaded}"
    log = tmp_path / "worker.log"
    with worker_process(settings, log):
        first = wait_for(client, post_job(client, uploaded, auth, "calibrate", CALIBRATE), auth, log=log)
        assert first["status"] == "succeeded", first
        assert first["result"]["calibration_corrections_used"] == 0
        assert client.patch(base, json={"auto_retrain_after": 2}, headers=auth).status_code == 200
        info = client.get(base, headers=auth).json()["video"]["info"]
        stored = client.put(f"{base}/corrections", params={"format": "png-zip"},
                            content=corrections_zip(int(info["height"]), int(info["width"])), headers=auth)
        assert stored.status_code == 200, stored.text
        retrain_id = stored.json()["retrain_job_id"]
        assert retrain_id is not None
        queued = client.get(f"/v1/jobs/{retrain_id}", headers=auth).json()
        assert queued["params"]["train"]["calibration_id"] == first["result"]["calibration_id"]
        # The retrain job must train briefly in a test: post one alike with the tests' epochs.
        assert client.post(f"/v1/jobs/{retrain_id}/cancel", headers=auth).status_code == 200
        retrain = wait_for(
            client, post_job(client, uploaded, auth, "retrain", {"train": TRAIN, "segment": {"frames": "0-9"}}),
            auth, log=log,
        )
        assert retrain["status"] == "succeeded", retrain
        result: dict[str, Any] = retrain["result"]
        assert result["corrections_used"] == len(CORRECTED)
        (model,) = [m for m in client.get(f"{base}/models", headers=auth).json()["items"]
                    if m["id"] == result["model_id"]]
        assert model["metrics"]["corrected_frames"] == list(CORRECTED)
        suggested = client.get(f"{base}/suggested-frames", params={"count": 3}, headers=auth)
        assert suggested.status_code == 200, suggested.text
        body = suggested.json()
        assert body["segmentation_id"] == result["segmentation_id"]
        frames = [item["frame"] for item in body["items"]]
        assert frames and not set(frames) & set(CORRECTED) and set(frames) <= set(range(10))
        # Training without them, to compare.
        plain = wait_for(client, post_job(client, uploaded, auth, "train", {**TRAIN, "use_corrections": False}),
                         auth, log=log)
        assert plain["status"] == "succeeded" and plain["result"]["corrections_used"] == 0
        # A calibration anchored by them.
        anchored = wait_for(client, post_job(client, uploaded, auth, "calibrate", CALIBRATE), auth, log=log)
        assert anchored["status"] == "succeeded", anchored
        assert anchored["result"]["calibration_corrections_used"] == len(CORRECTED)
        latest = client.get(f"{base}/calibration", headers=auth).json()["latest"]
        assert latest["id"] == anchored["result"]["calibration_id"]

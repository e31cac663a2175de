"""End to end: a real pipeline (calibrate, train, segment) run by a worker process with tiny
params, then every export decoded with the tools' own decoders to the masks the job stored."""

from __future__ import annotations

import io
import uuid
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from label_studio_converter.brush import decode_rle
from pycocotools import mask as coco_mask

from server.config import Settings
from server.db.engine import transaction
from server.runtime import Runtime
from server.segmentations.models import Segmentation

from ..databases import POSTGRESQL_ONLY
from ..helpers import Inputs
from ..jobs.workers import PIPELINE, wait_for, worker_process
from ..testclient import TestClient
from .test_encodings import decode_cvat

pytestmark = [pytest.mark.slow, POSTGRESQL_ONLY]  # runs a pipeline


Headers = dict[str, str]


def test_pipeline_masks_export_in_every_format(
    client: TestClient, auth: Headers, surgery_id: str, inputs: Inputs, settings: Settings, tmp_path: Path,
    runtime: Runtime,
) -> None:
    base = f"/v1/surgeries/{surgery_id}"
    for kind, body in (("video", inputs.video), ("joints", inputs.joints)):
        assert client.put(f"{base}/{kind}", content=body, headers=auth).status_code == 200
    log = tmp_path / "worker.log"
    with worker_process(settings, log):
        response = client.post(f"{base}/jobs", json={"kind": "pipeline", "params": PIPELINE}, headers=auth)
        assert response.status_code == 202, response.text
        job = wait_for(client, response.json()["id"], auth, timeout=300, log=log)
    assert job["status"] == "succeeded", job
    sid = job["result"]["segmentation_id"]
    with transaction(runtime.sessions) as session:  # the job stored the exports' encodings as it saved
        row = session.get(Segmentation, uuid.UUID(sid))
        assert row is not None and row.encodings_key and runtime.storage.exists(row.encodings_key)
    stored = {}
    for i in range(5):
        png = client.get(f"{base}/segmentations/{sid}/masks/{i}.png", headers=auth).content
        stored[i] = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_GRAYSCALE) == 1  # arm 0 (the only one)
    height, width = stored[0].shape

    def get(fmt: str) -> bytes:
        got = client.get(f"{base}/masks", params={"format": fmt}, headers=auth)
        assert got.status_code == 200, got.text
        return bytes(got.content)

    archive = zipfile.ZipFile(io.BytesIO(get("png-zip")))
    for i, mask in stored.items():
        png = cv2.imdecode(np.frombuffer(archive.read(f"{i:05d}.png"), np.uint8), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(png == 255, mask)

    coco = client.get(f"{base}/masks", params={"format": "coco"}, headers=auth).json()
    assert [im["id"] for im in coco["images"]] == list(stored)
    decoded = {i: np.zeros((height, width), dtype=bool) for i in stored}
    for ann in coco["annotations"]:
        rle = {"size": ann["segmentation"]["size"], "counts": ann["segmentation"]["counts"].encode()}
        decoded[ann["image_id"]] = coco_mask.decode(rle).astype(bool)
    assert all(np.array_equal(decoded[i], m) for i, m in stored.items())

    tasks = client.get(f"{base}/masks", params={"format": "labelstudio"}, headers=auth).json()
    for task in tasks:
        i = task["data"]["frame"]
        results = task["predictions"][0]["result"]
        got_mask = (
            decode_rle(results[0]["value"]["rle"]).reshape(height, width, 4)[..., 3] == 255
            if results
            else np.zeros((height, width), dtype=bool)
        )
        assert np.array_equal(got_mask, stored[i]), i

    root = ET.fromstring(get("cvat"))
    for image in root.findall("image"):
        i = int(image.get("id", ""))
        found = np.zeros((height, width), dtype=bool)
        for m in image.findall("mask"):
            counts = [int(v) for v in m.get("rle", "").split(",")]
            box = [int(m.get(k, "")) for k in ("left", "top", "width", "height")]
            found = decode_cvat(counts, *box, shape=(height, width))
        assert np.array_equal(found, stored[i]), i

    frame = client.get(f"{base}/frames/4.jpg", headers=auth)
    assert frame.status_code == 200 and cv2.imdecode(np.frombuffer(frame.content, np.uint8), 1).shape == (
        height, width, 3,
    )

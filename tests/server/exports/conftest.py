"""Fixtures of the export tests: a surgery with its video uploaded and a segmentation saved.

The segmentation is made through the segmentations repository with masks built here (real
rows and real files in storage, as a segment job saves them), so that every pixel is known;
test_pipeline.py makes one through the job machinery too.
"""

from __future__ import annotations

import copy
import uuid
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from server.db.engine import transaction
from server.runtime import Runtime
from server.segmentations.models import Segmentation, SegmentationMask
from server.segmentations.repository import SegmentationRepository
from ssts_engine.io import encode_mask_png, encode_png

from ..helpers import Inputs
from ..testclient import TestClient

Headers = dict[str, str]
SEGMENTED = (0, 1, 2, 3, 5, 8, 13)  # frame 5 has an empty mask, frame 8 a full one
ARM_FRAMES = (0, 1, 2, 5)  # of `two_arms`: frame 5 has no tool at all, frame 2 the right arm only


@dataclass
class Segmented:
    surgery_id: str
    segmentation_id: str
    masks: dict[int, NDArray[np.bool_]]  # frame -> the stored mask, True on the tool
    width: int
    height: int
    frame_count: int


def build_mask(frame: int, height: int, width: int) -> NDArray[np.bool_]:
    """A known mask per frame: a moving box and disc, one corner-touching, one empty, one full."""
    yy, xx = np.mgrid[0:height, 0:width]
    if frame == 5:
        return np.zeros((height, width), dtype=bool)
    if frame == 8:
        return np.ones((height, width), dtype=bool)
    mask = (abs(yy - height // 2) < height // 6) & (abs(xx - (width // 4 + 7 * frame)) < width // 8)
    mask |= (yy - height // 3) ** 2 + (xx - 2 * width // 3) ** 2 < (height // 7) ** 2
    if frame == 0:
        mask[:5, :9] = True  # the crop starts on the tool: CVAT's RLE begins with a 0
    if frame == 2:
        mask[::3, ::4] ^= True  # many short runs
    return mask


def save_segmentation(
    runtime: Runtime, surgery_id: str, masks: dict[int, NDArray[np.bool_]] | dict[int, NDArray[np.uint8]],
    encoding: str = "binary",
) -> str:
    """Saves masks as a segment job would: `binary` (0/255 PNGs of boolean masks) or `arms`
    (label maps, 0 background and i + 1 for arm i, stored as they are)."""
    with transaction(runtime.sessions) as session:
        repo = SegmentationRepository(session)
        sid = uuid.UUID(surgery_id)
        rows = [
            SegmentationMask(
                frame_index=i,
                storage_key=runtime.storage.put_bytes(
                    encode_png(np.asarray(m, np.uint8)) if encoding == "arms" else encode_mask_png(m)
                ).key,
                score=0.5 + i / 100,
            )
            for i, m in masks.items()
        ]
        segmentation = repo.add(
            Segmentation(
                surgery_id=sid,
                version=repo.next_version(sid),
                encoding=encoding,
                params={"frames": ",".join(map(str, masks))},
                frame_count=len(masks),
            ),
            rows,
        )
        return str(segmentation.id)


@pytest.fixture
def video_surgery(client: TestClient, auth: Headers, surgery_id: str, inputs: Inputs) -> str:
    response = client.put(f"/v1/surgeries/{surgery_id}/video", content=inputs.video, headers=auth)
    assert response.status_code == 200, response.text
    return surgery_id


@pytest.fixture
def segmented(client: TestClient, auth: Headers, video_surgery: str, runtime: Runtime) -> Segmented:
    video = client.get(f"/v1/surgeries/{video_surgery}", headers=auth).json()["video"]
    info = video["info"]
    width, height, count = int(info["width"]), int(info["height"]), int(info["frame_count"])
    masks = {i: build_mask(i, height, width) for i in SEGMENTED}
    segmentation_id = save_segmentation(runtime, video_surgery, masks)
    return Segmented(video_surgery, segmentation_id, masks, width, height, count)


@pytest.fixture
def two_arms(client: TestClient, auth: Headers, description: dict[str, Any], inputs: Inputs, runtime: Runtime) -> Any:
    """A surgery with arms "left" and "right", its video, and label maps of `ARM_FRAMES`:
    (surgery id, {frame: label map}, height, width)."""
    doc = copy.deepcopy(description)
    right = copy.deepcopy(doc["robot"]["arms"][0])
    right["name"] = "right"
    right["joints"] = {k: f"right.{k}" for k in right["joints"]}
    doc["robot"]["arms"].append(right)
    created = client.post("/v1/surgeries", json=doc, headers=auth)
    assert created.status_code == 201, created.text
    surgery_id = created.json()["id"]
    assert client.put(f"/v1/surgeries/{surgery_id}/video", content=inputs.video, headers=auth).status_code == 200
    info = client.get(f"/v1/surgeries/{surgery_id}", headers=auth).json()["video"]["info"]
    height, width = int(info["height"]), int(info["width"])
    labels: dict[int, NDArray[np.uint8]] = {}
    for i in ARM_FRAMES:
        label = np.zeros((height, width), np.uint8)
        tool = build_mask(i, height, width)
        label[tool] = 1
        label[tool & (np.arange(width)[None, :] >= width // 2)] = 2  # the right half is the right arm
        if i == 2:
            label[label == 1] = 2
        labels[i] = label
    save_segmentation(runtime, surgery_id, labels, encoding="arms")
    return surgery_id, labels, height, width

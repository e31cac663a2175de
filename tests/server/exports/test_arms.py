"""One category per arm: a two-arm surgery's label maps exported, each arm decoded back with
the tools' own decoders to its own pixels."""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
import zipfile
from typing import Any

import cv2
import numpy as np
from label_studio_converter.brush import decode_rle
from numpy.typing import NDArray
from pycocotools import mask as coco_mask

from ..testclient import TestClient
from .conftest import ARM_FRAMES as FRAMES
from .test_encodings import decode_cvat

Headers = dict[str, str]


def _get(client: TestClient, surgery_id: str, auth: Headers, fmt: str) -> bytes:
    response = client.get(f"/v1/surgeries/{surgery_id}/masks", params={"format": fmt}, headers=auth)
    assert response.status_code == 200, response.text
    return bytes(response.content)


def test_coco_has_one_category_per_arm(client: TestClient, auth: Headers, two_arms: Any) -> None:
    surgery_id, labels, height, width = two_arms
    coco = client.get(f"/v1/surgeries/{surgery_id}/masks", params={"format": "coco"}, headers=auth).json()
    assert coco["categories"] == [
        {"id": 1, "name": "left", "supercategory": "instrument"},
        {"id": 2, "name": "right", "supercategory": "instrument"},
    ]
    seen: dict[tuple[int, int], NDArray[np.bool_]] = {}
    for ann in coco["annotations"]:
        rle = {"size": ann["segmentation"]["size"], "counts": ann["segmentation"]["counts"].encode()}
        key = (ann["image_id"], ann["category_id"])
        assert key not in seen
        seen[key] = coco_mask.decode(rle).astype(bool)
        assert ann["area"] == int(seen[key].sum())
    for i, label in labels.items():
        for arm in (1, 2):
            expected = label == arm
            assert np.array_equal(seen.get((i, arm), np.zeros((height, width), bool)), expected), (i, arm)
            assert ((i, arm) in seen) == bool(expected.any())


def test_labelstudio_has_one_region_per_arm(client: TestClient, auth: Headers, two_arms: Any) -> None:
    surgery_id, labels, height, width = two_arms
    tasks = client.get(f"/v1/surgeries/{surgery_id}/masks", params={"format": "labelstudio"}, headers=auth).json()
    assert [t["data"]["frame"] for t in tasks] == list(FRAMES)
    for task in tasks:
        i = task["data"]["frame"]
        regions = {r["value"]["brushlabels"][0]: r for r in task["predictions"][0]["result"]}
        expected = {name: labels[i] == arm for arm, name in ((1, "left"), (2, "right")) if (labels[i] == arm).any()}
        assert set(regions) == set(expected), i
        assert len({r["id"] for r in regions.values()}) == len(regions)
        for name, mask in expected.items():
            decoded = decode_rle(regions[name]["value"]["rle"]).reshape(height, width, 4)[..., 3] == 255
            assert np.array_equal(decoded, mask), (i, name)


def test_cvat_has_one_label_and_mask_per_arm(client: TestClient, auth: Headers, two_arms: Any) -> None:
    surgery_id, labels, height, width = two_arms
    root = ET.fromstring(_get(client, surgery_id, auth, "cvat"))
    assert [lab.findtext("name") for lab in root.iterfind("meta/task/labels/label")] == ["left", "right"]
    for image in root.findall("image"):
        i = int(image.get("id", ""))
        found = {name: np.zeros((height, width), bool) for name in ("left", "right")}
        for m in image.findall("mask"):
            counts = [int(v) for v in m.get("rle", "").split(",")]
            box = [int(m.get(k, "")) for k in ("left", "top", "width", "height")]
            found[m.get("label", "")] |= decode_cvat(counts, *box, shape=(height, width))
        assert np.array_equal(found["left"], labels[i] == 1), i
        assert np.array_equal(found["right"], labels[i] == 2), i


def test_png_masks_are_the_union_of_the_arms(client: TestClient, auth: Headers, two_arms: Any) -> None:
    surgery_id, labels, _, _ = two_arms
    archive = zipfile.ZipFile(io.BytesIO(_get(client, surgery_id, auth, "png-zip")))
    for i, label in labels.items():
        png = cv2.imdecode(np.frombuffer(archive.read(f"{i:05d}.png"), np.uint8), cv2.IMREAD_UNCHANGED)
        assert set(np.unique(png).tolist()) <= {0, 255}
        assert np.array_equal(png == 255, label != 0), i
        single = client.get(f"/v1/surgeries/{surgery_id}/frames/{i}/mask.png", headers=auth)
        assert single.status_code == 200
        one = cv2.imdecode(np.frombuffer(single.content, np.uint8), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(one == 255, label != 0) and set(np.unique(one).tolist()) <= {0, 255}, i

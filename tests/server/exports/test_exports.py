"""The mask exports through HTTP, decoded back with the tools' own decoders to the stored pixels."""

from __future__ import annotations

import gzip
import io
import itertools
import json
import uuid
import xml.etree.ElementTree as ET
import zipfile
from typing import Any

import cv2
import numpy as np
import pytest
from label_studio_converter.brush import decode_rle
from pycocotools import mask as coco_mask
from sqlalchemy import select

from server.db.engine import transaction
from server.exports import service
from server.runtime import Runtime
from server.segmentations.models import Segmentation, SegmentationMask
from server.storage import LocalStorage

from ..helpers import assert_problem
from ..testclient import TestClient
from .conftest import SEGMENTED, Segmented, build_mask, save_segmentation
from .test_encodings import decode_cvat

Headers = dict[str, str]


def export(client: TestClient, s: Segmented, auth: Headers, fmt: str, **query: str) -> Any:
    response = client.get(f"/v1/surgeries/{s.surgery_id}/masks", params={"format": fmt, **query}, headers=auth)
    assert response.status_code == 200, response.text
    return response


def timestamps(client: TestClient, s: Segmented, auth: Headers) -> dict[int, float]:
    """The video's frame timestamps, as the server stored them (from one export's own mapping)."""
    doc = json.loads(zipfile.ZipFile(io.BytesIO(export(client, s, auth, "png-zip").content)).read("frames.json"))
    return {int(k): v for k, v in doc["timestamps_s"].items()}


def test_png_zip(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    response = export(client, segmented, auth, "png-zip")
    assert response.headers["content-type"] == "application/zip"
    assert "attachment" in response.headers["content-disposition"]
    archive = zipfile.ZipFile(io.BytesIO(response.content))
    assert sorted(archive.namelist()) == sorted([f"{i:05d}.png" for i in SEGMENTED] + ["frames.json"])
    for i in SEGMENTED:
        png = cv2.imdecode(np.frombuffer(archive.read(f"{i:05d}.png"), np.uint8), cv2.IMREAD_UNCHANGED)
        assert png.dtype == np.uint8 and set(np.unique(png)) <= {0, 255}
        assert np.array_equal(png == 255, segmented.masks[i])
    index = json.loads(archive.read("frames.json"))
    assert index["frame_numbering"] == "0-based" and sorted(map(int, index["timestamps_s"])) == list(SEGMENTED)
    times = [index["timestamps_s"][str(i)] for i in SEGMENTED]
    assert times[0] == 0.0 and all(b > a for a, b in itertools.pairwise(times))


def test_coco_decodes_with_pycocotools(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    doc = export(client, segmented, auth, "coco").json()
    times = timestamps(client, segmented, auth)
    assert doc["categories"] == [{"id": 1, "name": "tool", "supercategory": "instrument"}]
    images = {im["id"]: im for im in doc["images"]}
    assert sorted(images) == list(SEGMENTED)
    for i, image in images.items():
        assert image["file_name"] == f"frame_{i:06d}.jpg" and image["timestamp_s"] == times[i]
        assert (image["width"], image["height"]) == (segmented.width, segmented.height)
    by_image = {a["image_id"]: a for a in doc["annotations"]}
    assert 5 not in by_image  # the empty mask has no annotation
    assert len({a["id"] for a in doc["annotations"]}) == len(doc["annotations"])
    for i, ann in by_image.items():
        rle = {"size": ann["segmentation"]["size"], "counts": ann["segmentation"]["counts"].encode()}
        decoded = coco_mask.decode(rle).astype(bool)
        assert np.array_equal(decoded, segmented.masks[i]), i
        assert ann["area"] == int(segmented.masks[i].sum()) and ann["category_id"] == 1 and ann["iscrowd"] == 0
        assert ann["bbox"] == [float(v) for v in coco_mask.toBbox(rle)]


def test_labelstudio_decodes_with_the_converter(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    tasks = export(client, segmented, auth, "labelstudio").json()
    times = timestamps(client, segmented, auth)
    assert [t["data"]["frame"] for t in tasks] == list(SEGMENTED)
    for task in tasks:
        i = task["data"]["frame"]
        assert task["data"]["surgery"] == segmented.surgery_id and task["data"]["timestamp_s"] == times[i]
        image = f"http://testserver/v1/surgeries/{segmented.surgery_id}/frames/{i}.jpg"
        assert task["data"]["image"].split("?")[0] == image  # signed: tests/server/auth/test_links.py
        (prediction,) = task["predictions"]
        assert prediction["model_version"] == "ssts-segmentation-v1"
        assert prediction["score"] == pytest.approx(0.5 + i / 100)
        if i == 5:
            assert prediction["result"] == []
            continue
        (result,) = prediction["result"]
        assert result["type"] == "brushlabels" and result["from_name"] == "tool" and result["to_name"] == "image"
        assert (result["original_width"], result["original_height"]) == (segmented.width, segmented.height)
        value = result["value"]
        assert value["format"] == "rle" and value["brushlabels"] == ["tool"]
        assert all(type(v) is int for v in value["rle"])
        rgba = decode_rle(value["rle"]).reshape(segmented.height, segmented.width, 4)
        assert set(np.unique(rgba[..., 3])) <= {0, 255}
        assert np.array_equal(rgba[..., 3] == 255, segmented.masks[i]), i


def test_cvat_decodes_to_the_masks(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    response = export(client, segmented, auth, "cvat")
    assert response.headers["content-type"].startswith("application/xml")
    root = ET.fromstring(response.content)
    assert root.tag == "annotations" and root.findtext("version") == "1.1"
    assert [lab.findtext("name") for lab in root.iter("label")] == ["tool"]
    times = timestamps(client, segmented, auth)
    mapping = {int(f.get("id", "")): float(f.get("timestamp_s", "")) for f in root.iter("frame")}
    assert mapping == {i: times[i] for i in SEGMENTED}
    images = root.findall("image")
    assert [int(im.get("id", "")) for im in images] == list(SEGMENTED)
    for image in images:
        i = int(image.get("id", ""))
        assert image.get("name") == f"frame_{i:06d}"
        assert (int(image.get("width", "")), int(image.get("height", ""))) == (segmented.width, segmented.height)
        masks = image.findall("mask")
        if i == 5:
            assert masks == []
            continue
        (mask,) = masks
        assert mask.get("label") == "tool"
        counts = [int(v) for v in mask.get("rle", "").split(",")]
        box = [int(mask.get(k, "")) for k in ("left", "top", "width", "height")]
        decoded = decode_cvat(counts, *box, shape=(segmented.height, segmented.width))
        assert np.array_equal(decoded, segmented.masks[i]), i
        if i == 0:
            assert counts[0] == 0 and box[:2] == [0, 0]  # the crop starts on the tool


@pytest.mark.parametrize(("frames", "expected"), [("1-3", [1, 2, 3]), ("13,0,5", [0, 5, 13]), ("8", [8])])
def test_frame_selection(
    client: TestClient, auth: Headers, segmented: Segmented, frames: str, expected: list[int]
) -> None:
    coco = export(client, segmented, auth, "coco", frames=frames).json()
    assert [im["id"] for im in coco["images"]] == expected
    tasks = export(client, segmented, auth, "labelstudio", frames=frames).json()
    assert [t["data"]["frame"] for t in tasks] == expected
    archive = zipfile.ZipFile(io.BytesIO(export(client, segmented, auth, "png-zip", frames=frames).content))
    assert sorted(archive.namelist()) == sorted([f"{i:05d}.png" for i in expected] + ["frames.json"])


def test_the_newest_segmentation_unless_one_is_named(
    client: TestClient, auth: Headers, segmented: Segmented, runtime: Runtime
) -> None:
    h, w = segmented.height, segmented.width
    newer = {i: ~build_mask(i, h, w) for i in (0, 1)}
    newer_id = save_segmentation(runtime, segmented.surgery_id, newer)
    coco = export(client, segmented, auth, "coco").json()
    assert [im["id"] for im in coco["images"]] == [0, 1] and coco["info"]["version"] == "2"
    rle = coco["annotations"][0]["segmentation"]
    assert np.array_equal(coco_mask.decode({**rle, "counts": rle["counts"].encode()}).astype(bool), newer[0])
    older = export(client, segmented, auth, "coco", segmentation_id=segmented.segmentation_id).json()
    assert [im["id"] for im in older["images"]] == list(SEGMENTED)
    one = client.get(f"/v1/surgeries/{segmented.surgery_id}/frames/1/mask.png", headers=auth)
    assert one.status_code == 200 and one.headers["content-type"] == "image/png"
    png = cv2.imdecode(np.frombuffer(one.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert set(np.unique(png)) <= {0, 255} and np.array_equal(png == 255, newer[1])
    old_one = client.get(
        f"/v1/surgeries/{segmented.surgery_id}/frames/1/mask.png",
        params={"segmentation_id": segmented.segmentation_id},
        headers=auth,
    )
    png = cv2.imdecode(np.frombuffer(old_one.content, np.uint8), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(png == 255, segmented.masks[1])
    assert newer_id != segmented.segmentation_id


def test_unknown_format_is_400(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    response = client.get(f"/v1/surgeries/{segmented.surgery_id}/masks", params={"format": "yolo"}, headers=auth)
    assert_problem(response, 400, "export-format-unknown", "'yolo'", "png-zip, coco, labelstudio, cvat")
    missing = client.get(f"/v1/surgeries/{segmented.surgery_id}/masks", headers=auth)
    assert_problem(missing, 422, "invalid-request", "format")


@pytest.mark.parametrize("frames", ["abc", "3-1", "0-30", "-2", "1,,x", "²", "9" * 5000, "0-999999999", "0-2,٣"])
def test_bad_frame_selection_is_400(client: TestClient, auth: Headers, segmented: Segmented, frames: str) -> None:
    response = client.get(
        f"/v1/surgeries/{segmented.surgery_id}/masks", params={"format": "coco", "frames": frames}, headers=auth
    )
    assert_problem(response, 400, "frame-selection-invalid", f"frames={frames!r}", "0-based")


def test_frames_not_segmented_is_409(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    response = client.get(
        f"/v1/surgeries/{segmented.surgery_id}/masks", params={"format": "cvat", "frames": "3-6"}, headers=auth
    )
    body = assert_problem(response, 409, "frames-not-segmented", "frames 4, 6 are not in the segmentation")
    assert body["missing"] == [4, 6]
    one = client.get(f"/v1/surgeries/{segmented.surgery_id}/frames/4/mask.png", headers=auth)
    assert_problem(one, 404, "frame-not-found", "no mask for frame 4")


def test_no_segmentation_yet_is_409(client: TestClient, auth: Headers, video_surgery: str) -> None:
    for url in (f"/v1/surgeries/{video_surgery}/masks?format=coco", f"/v1/surgeries/{video_surgery}/frames/0/mask.png"):
        assert_problem(client.get(url, headers=auth), 409, "no-segmentation", "run a segment job first")


def test_unknown_segmentation_is_404(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    response = client.get(
        f"/v1/surgeries/{segmented.surgery_id}/masks",
        params={"format": "coco", "segmentation_id": "00000000-0000-4000-8000-000000000000"},
        headers=auth,
    )
    assert_problem(response, 404, "segmentation-not-found")


def test_another_organisation_gets_404(
    client: TestClient, auth: Headers, other_auth: Headers, segmented: Segmented
) -> None:
    base = f"/v1/surgeries/{segmented.surgery_id}"
    for url in (f"{base}/masks?format=coco", f"{base}/masks?format=png-zip", f"{base}/frames/0.jpg",
                f"{base}/frames/0/mask.png"):
        assert_problem(client.get(url, headers=other_auth), 404, "surgery-not-found")
        assert client.get(url).status_code == 401


def _encodings_key(runtime: Runtime, segmentation_id: str) -> str | None:
    with transaction(runtime.sessions) as session:
        row = session.get(Segmentation, uuid.UUID(segmentation_id))
        assert row is not None
        return row.encodings_key


def test_encodings_are_stored_once_and_removed_with_the_surgery(
    client: TestClient, auth: Headers, segmented: Segmented, runtime: Runtime, storage: LocalStorage
) -> None:
    assert _encodings_key(runtime, segmented.segmentation_id) is None  # saved before any export
    first = export(client, segmented, auth, "labelstudio").content
    key = _encodings_key(runtime, segmented.segmentation_id)
    assert key is not None and storage.exists(key)  # computed lazily, then stored
    service.CACHE = service.EncodingCache()  # a fresh process: read from the stored file
    try:
        for row_key in _mask_keys(runtime, segmented.segmentation_id):
            storage.delete(row_key)  # so a second encoding from the PNGs would fail
        assert export(client, segmented, auth, "labelstudio").content == first
        coco = export(client, segmented, auth, "coco").json()
        rle = coco["annotations"][0]["segmentation"]
        assert np.array_equal(coco_mask.decode({**rle, "counts": rle["counts"].encode()}).astype(bool),
                              segmented.masks[coco["annotations"][0]["image_id"]])
    finally:
        service.CACHE = service.EncodingCache()
    assert client.delete(f"/v1/surgeries/{segmented.surgery_id}", headers=auth).status_code == 204
    assert not storage.exists(key)
    assert [f for f in storage.files() if not f.startswith(".staging")] == []


def _mask_keys(runtime: Runtime, segmentation_id: str) -> list[str]:
    with transaction(runtime.sessions) as session:
        return list(
            session.scalars(
                select(SegmentationMask.storage_key).where(
                    SegmentationMask.segmentation_id == uuid.UUID(segmentation_id)
                )
            )
        )


@pytest.mark.parametrize("fmt", ["png-zip", "labelstudio"])
def test_gzip_for_clients_that_accept_it(client: TestClient, auth: Headers, segmented: Segmented, fmt: str) -> None:
    url = f"/v1/surgeries/{segmented.surgery_id}/masks"
    identity = client.get(url, params={"format": fmt}, headers={**auth, "Accept-Encoding": "identity"})
    assert "content-encoding" not in identity.headers and "Accept-Encoding" in identity.headers["vary"]
    with client.stream("GET", url, params={"format": fmt}, headers={**auth, "Accept-Encoding": "gzip"}) as r:
        raw = b"".join(r.iter_raw())
        assert r.headers["content-encoding"] == "gzip" and "Accept-Encoding" in r.headers["vary"]
        assert int(r.headers["content-length"]) == len(raw) < len(identity.content)
    assert gzip.decompress(raw) == identity.content
    refused = client.get(url, params={"format": fmt}, headers={**auth, "Accept-Encoding": "*, gzip;q=0"})
    assert "content-encoding" not in refused.headers and refused.content == identity.content


@pytest.mark.parametrize(
    ("header", "accepted"),
    [(None, False), ("", False), ("identity", False), ("br, zstd", False), ("gzip", True), ("GZIP", True),
     ("gzip, deflate, br", True), ("deflate;q=0.5, gzip;q=0.1", True), ("gzip;q=0", False), ("gzip; q=0.0", False),
     ("*", True), ("*;q=0", False), ("*, gzip;q=0", False), ("x-gzip", True), ("gzip;q=abc", False)],
)
def test_accepts_gzip(header: str | None, accepted: bool) -> None:
    assert service.accepts_gzip(header) is accepted

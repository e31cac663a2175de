"""cvat-mask (CVAT's Segmentation mask 1.1) and cvat-video (CVAT for video 1.1), read back as
CVAT's importers read them, to the stored pixels."""

from __future__ import annotations

import io
import xml.etree.ElementTree as ET
import zipfile
from typing import Any

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from server.runtime import Runtime

from ..testclient import TestClient
from .conftest import ARM_FRAMES, Segmented, build_mask, save_segmentation
from .test_encodings import decode_cvat

Headers = dict[str, str]
# The PASCAL VOC palette's first colours (its devkit's `labelcolormap`), which VOC-style
# masks give labels and instances by their index.
VOC_COLORS = [(0, 0, 0), (128, 0, 0), (0, 128, 0), (128, 128, 0), (0, 0, 128), (128, 0, 128)]


def _export(client: TestClient, surgery_id: str, auth: Headers, fmt: str, **query: str) -> bytes:
    response = client.get(f"/v1/surgeries/{surgery_id}/masks", params={"format": fmt, **query}, headers=auth)
    assert response.status_code == 200, response.text
    return bytes(response.content)


def read_cvat_mask(body: bytes) -> tuple[list[str], list[str], dict[str, NDArray[np.uint8]], dict[str, Any]]:
    """Label names in labelmap.txt order, the listed frame names, and per name its label map
    (the SegmentationClass colours looked up in labelmap.txt) and instance colours (RGB)."""
    archive = zipfile.ZipFile(io.BytesIO(body))
    lines = archive.read("labelmap.txt").decode().splitlines()
    assert lines[0] == "# label:color_rgb:parts:actions"
    names, colors = [], []
    for line in lines[1:]:
        name, rgb, parts, actions = line.split(":")
        assert parts == actions == ""
        names.append(name)
        colors.append(tuple(int(c) for c in rgb.split(",")))
    listed = archive.read("ImageSets/Segmentation/default.txt").decode().split()
    labels: dict[str, NDArray[np.uint8]] = {}
    instances: dict[str, Any] = {}
    for name in listed:
        rgb = _rgb(archive.read(f"SegmentationClass/{name}.png"))
        label = np.full(rgb.shape[:2], 255, np.uint8)
        for value, color in enumerate(colors):
            label[(rgb == color).all(axis=2)] = value
        assert (label != 255).all(), "a colour not in labelmap.txt"
        labels[name] = label
        instances[name] = _rgb(archive.read(f"SegmentationObject/{name}.png"))
    return names, listed, labels, instances


def _rgb(png: bytes) -> NDArray[np.uint8]:
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_UNCHANGED)
    assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8  # 8-bit RGB, no alpha
    out: NDArray[np.uint8] = image[..., ::-1]
    return out


def test_cvat_mask_of_two_arms(client: TestClient, auth: Headers, two_arms: Any) -> None:
    surgery_id, labels, height, width = two_arms
    body = _export(client, surgery_id, auth, "cvat-mask")
    names, listed, got, instances = read_cvat_mask(body)
    assert names == ["background", "left", "right"]
    lines = zipfile.ZipFile(io.BytesIO(body)).read("labelmap.txt").decode().splitlines()
    assert lines[1:] == ["background:0,0,0::", "left:128,0,0::", "right:0,128,0::"]
    assert listed == [f"frame_{i:06d}" for i in ARM_FRAMES]
    for i in ARM_FRAMES:
        name = f"frame_{i:06d}"
        assert got[name].shape == (height, width)
        assert np.array_equal(got[name], labels[i]), i
        # One instance per arm, coloured by the VOC palette at its id (the arm's label value).
        expected = np.array(VOC_COLORS, np.uint8)[labels[i]]
        assert np.array_equal(instances[name], expected), i


def test_cvat_mask_of_a_binary_segmentation(client: TestClient, auth: Headers, segmented: Segmented) -> None:
    names, listed, got, _ = read_cvat_mask(_export(client, segmented.surgery_id, auth, "cvat-mask", frames="3,5,8"))
    assert names == ["background", "tool"]
    assert listed == [f"frame_{i:06d}" for i in (3, 5, 8)]
    for i in (3, 5, 8):
        assert np.array_equal(got[f"frame_{i:06d}"], segmented.masks[i].astype(np.uint8)), i
    assert not got["frame_000005"].any() and got["frame_000008"].all()  # empty and full frames


def read_cvat_video_as_cvat(root: ET.Element, shape: tuple[int, int]) -> dict[tuple[int, str], NDArray[np.bool_]]:
    """What CVAT's importer (`load_anno` in cvat/apps/dataset_manager/formats/cvat.py) makes
    of the tracks: a mask track becomes one shape, its first keyframe's mask on its frame."""
    shapes: dict[tuple[int, str], NDArray[np.bool_]] = {}
    for track in root.iter("track"):
        keyframes = [m for m in track.findall("mask") if m.get("keyframe") == "1"]
        first = keyframes[0]
        counts = [int(v) for v in first.get("rle", "").split(",")]
        box = [int(first.get(k, "")) for k in ("left", "top", "width", "height")]
        key = (int(first.get("frame", "")), track.get("label", ""))
        assert key not in shapes
        shapes[key] = decode_cvat(counts, *box, shape=shape)
    return shapes


def test_cvat_video_of_two_arms(client: TestClient, auth: Headers, two_arms: Any) -> None:
    surgery_id, labels, height, width = two_arms
    root = ET.fromstring(_export(client, surgery_id, auth, "cvat-video"))
    assert root.tag == "annotations" and root.findtext("version") == "1.1"
    task = root.find("meta/task")
    assert task is not None
    fields = [task.findtext(k) for k in ("size", "mode", "start_frame", "stop_frame")]
    assert fields == ["30", "interpolation", "0", "29"]
    assert [(lab.findtext("name"), lab.findtext("type")) for lab in task.iterfind("labels/label")] == [
        ("left", "mask"), ("right", "mask"),
    ]
    assert (task.findtext("original_size/width"), task.findtext("original_size/height")) == (str(width), str(height))
    assert [int(f.get("id", "")) for f in root.iterfind("meta/ssts_frames/frame")] == list(ARM_FRAMES)
    shapes = read_cvat_video_as_cvat(root, (height, width))
    expected = {(i, name): labels[i] == value for i in ARM_FRAMES for value, name in ((1, "left"), (2, "right"))}
    assert set(shapes) == {key for key, mask in expected.items() if mask.any()}
    for key, mask in shapes.items():
        assert np.array_equal(mask, expected[key]), key
    tracks = root.findall("track")
    assert [t.get("id") for t in tracks] == [str(k) for k in range(len(tracks))]
    for track in tracks:
        assert track.get("source") == "auto"
        shown, ends = track.findall("mask")  # the mask on its frame, then outside from the next
        assert [shown.get(k) for k in ("keyframe", "outside", "occluded", "z_order")] == ["1", "0", "0", "0"]
        assert [ends.get(k) for k in ("keyframe", "outside")] == ["1", "1"]
        assert int(ends.get("frame", "")) == int(shown.get("frame", "")) + 1


def test_cvat_video_track_at_the_last_frame_has_no_end(
    client: TestClient, auth: Headers, video_surgery: str, runtime: Runtime
) -> None:
    """CVAT's task ends at its stop_frame: a mask on the video's last frame is not followed."""
    video = client.get(f"/v1/surgeries/{video_surgery}", headers=auth).json()["video"]["info"]
    height, width, last = int(video["height"]), int(video["width"]), int(video["frame_count"]) - 1
    save_segmentation(runtime, video_surgery, {i: build_mask(i, height, width) for i in (last - 1, last)})
    root = ET.fromstring(_export(client, video_surgery, auth, "cvat-video"))
    frames = [[int(m.get("frame", "")) for m in t.findall("mask")] for t in root.findall("track")]
    assert frames == [[last - 1, last], [last]]
    assert [lab.findtext("name") for lab in root.iterfind("meta/task/labels/label")] == ["tool"]


@pytest.mark.parametrize("fmt", ["cvat-mask", "cvat-video"])
def test_the_cvat_formats_refuse_frames_not_segmented(
    client: TestClient, auth: Headers, segmented: Segmented, fmt: str
) -> None:
    response = client.get(
        f"/v1/surgeries/{segmented.surgery_id}/masks", params={"format": fmt, "frames": "0-4"}, headers=auth
    )
    assert response.status_code == 409 and response.json()["missing"] == [4]

"""`client.corrections` and `ssts-client corrections ...` against the real server: corrections
sent as the tools' files, stored per frame and versioned, read back pixel for pixel, refused
whole with the server's detail; `surgeries.update(auto_retrain_after=)`; the suggested frames."""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from pycocotools import mask as coco_mask

from clients import ApiError, Client, CorrectionsStored
from clients.corrections import labels_param, parse_labels
from clients.exports import frame_set
from ssts_engine.io import decode_png, encode_png
from ssts_engine.synth import SyntheticSurgeryFiles

from .conftest import LiveServer, PipelineRun
from .stubs import Reply, Request, StubServer
from .test_cli import Cli, one_error_line


@dataclass(frozen=True)
class Video:
    """A surgery of its own, its video uploaded (no segmentation, no calibration)."""

    token: str
    surgery_id: str
    arms: list[str]
    height: int
    width: int
    frame_count: int


def two_arms(description: dict[str, Any]) -> dict[str, Any]:
    """The synthetic surgery's description with a second arm, `right`, a copy of `left`."""
    left = description["robot"]["arms"][0]
    right = {**left, "name": "right", "joints": {k: f"right.{k}" for k in left["joints"]}}
    return {**description, "robot": {**description["robot"], "arms": [left, right]}}


def new_video(server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]) -> Video:
    token = server.token()
    with Client(server.url, token) as client:
        surgery = client.surgeries.create(description)
        video = client.surgeries.upload_video(surgery.id, synthetic.video)
    arms = [str(arm["name"]) for arm in description["robot"]["arms"]]
    info = video.info
    return Video(token, surgery.id, arms, int(info["height"]), int(info["width"]), int(info["frame_count"]))


@pytest.fixture
def video(server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]) -> Video:
    return new_video(server, synthetic, description)


@pytest.fixture
def two_arm_video(server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]) -> Video:
    return new_video(server, synthetic, two_arms(description))


@pytest.fixture
def owner(server: LiveServer, video: Video) -> Iterator[Client]:
    with Client(server.url, video.token) as client:
        yield client


def box(video: Video, value: int = 1, left: int = 10, top: int = 20) -> NDArray[np.uint8]:
    labels = np.zeros((video.height, video.width), np.uint8)
    labels[top : top + video.height // 4, left : left + video.width // 5] = value
    return labels


def png_zip(maps: dict[int, NDArray[np.uint8]]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for frame, labels in maps.items():
            archive.writestr(f"frame_{frame:06d}.png", encode_png(labels))
    return buffer.getvalue()


def coco(video: Video, frame: int, masks: dict[str, NDArray[np.bool_]]) -> bytes:
    """A COCO instances file of one image, a compressed-RLE annotation per category."""
    names = list(masks)
    annotations = []
    for k, name in enumerate(names):
        rle = coco_mask.encode(np.asfortranarray(masks[name].astype(np.uint8)))
        annotations.append({
            "id": k + 1, "image_id": 1, "category_id": k + 1, "iscrowd": 1,
            "segmentation": {"size": rle["size"], "counts": rle["counts"].decode()},
        })
    doc = {
        "images": [{"id": 1, "file_name": f"frame_{frame:06d}.jpg", "width": video.width, "height": video.height}],
        "categories": [{"id": k + 1, "name": name} for k, name in enumerate(names)],
        "annotations": annotations,
    }
    return json.dumps(doc).encode()


def test_put_list_mask_and_delete(owner: Client, video: Video, tmp_path: Path) -> None:
    maps = {2: box(video), 7: box(video, left=60)}
    archive = tmp_path / "fixed.zip"
    archive.write_bytes(png_zip(maps))
    stored = owner.corrections.put(video.surgery_id, archive, "png-zip", source="fixed by hand")  # a path: streamed
    assert isinstance(stored, CorrectionsStored)
    assert [(c.frame, c.version, c.source) for c in stored.stored] == [(2, 1, "fixed by hand"), (7, 1, "fixed by hand")]
    assert stored.flagged == [] and stored.retrain_job_id is None
    assert [[(a.name, a.pixels, a.flag) for a in c.arms] for c in stored.stored] == [
        [(video.arms[0], int(maps[2].sum()), None)], [(video.arms[0], int(maps[7].sum()), None)]
    ]
    # The same frame again (bytes this time) is its next version; the list holds the newest of each frame.
    again = box(video, left=100, top=40)
    (newer,) = owner.corrections.put(video.surgery_id, png_zip({2: again}), "png-zip").stored
    assert (newer.frame, newer.version, newer.source) == (2, 2, "png-zip upload")
    listed = owner.corrections.list(video.surgery_id)
    assert [(c.frame, c.version) for c in listed] == [(2, 2), (7, 1)]
    assert listed[0].created_at is not None and listed[0].created_at.tzinfo is not None
    assert np.array_equal(decode_png(owner.corrections.mask(video.surgery_id, 2)), again)
    assert np.array_equal(decode_png(owner.corrections.mask(video.surgery_id, 7)), maps[7])

    owner.corrections.delete(video.surgery_id, 7)
    assert [c.frame for c in owner.corrections.list(video.surgery_id)] == [2]
    with pytest.raises(ApiError) as caught:
        owner.corrections.delete(video.surgery_id, 7)
    assert (caught.value.status, caught.value.slug) == (404, "correction-not-found")
    with pytest.raises(ApiError, match="no correction of frame 7"):
        owner.corrections.mask(video.surgery_id, 7)


def test_a_file_with_a_frame_outside_the_video_stores_nothing(owner: Client, video: Video) -> None:
    with pytest.raises(ApiError) as caught:
        owner.corrections.put(video.surgery_id, png_zip({1: box(video), 999: box(video)}), "png-zip")
    assert (caught.value.status, caught.value.slug) == (422, "corrections-unmatched")
    assert "frame 999, outside the video's frames 0-29" in str(caught.value)
    assert owner.corrections.list(video.surgery_id) == []


def test_labels_map_the_tools_labels_to_the_arms(server: LiveServer, two_arm_video: Video) -> None:
    video = two_arm_video
    driver, grasper = box(video).astype(bool), box(video, left=200).astype(bool)
    body = coco(video, 4, {"Needle driver": driver, "Grasper": grasper})
    with Client(server.url, video.token) as client:
        with pytest.raises(ApiError) as caught:
            client.corrections.put(video.surgery_id, body, "coco")
        assert caught.value.slug == "corrections-unknown-labels"
        assert "'Grasper', 'Needle driver' name no arm" in str(caught.value)
        stored = client.corrections.put(
            video.surgery_id, body, "coco", labels={"Needle driver": "right", "Grasper": "left"}
        )
        ((arm_left, arm_right),) = [c.arms for c in stored.stored]
        assert (arm_left.name, arm_left.pixels, arm_right.name, arm_right.pixels) == (
            "left", int(grasper.sum()), "right", int(driver.sum())
        )
        expected = np.where(grasper, 1, np.where(driver, 2, 0)).astype(np.uint8)
        assert np.array_equal(decode_png(client.corrections.mask(video.surgery_id, 4)), expected)


def test_auto_retrain_after_is_a_surgery_setting(owner: Client, video: Video) -> None:
    assert owner.surgeries.get(video.surgery_id).auto_retrain_after is None
    updated = owner.surgeries.update(video.surgery_id, auto_retrain_after=3)
    assert (updated.id, updated.auto_retrain_after) == (video.surgery_id, 3)
    assert owner.surgeries.get(video.surgery_id).auto_retrain_after == 3
    assert owner.surgeries.update(video.surgery_id, auto_retrain_after=None).auto_retrain_after is None
    with pytest.raises(ApiError) as caught:
        owner.surgeries.update(video.surgery_id, auto_retrain_after=0)
    assert caught.value.status == 422
    # Without a calibration there is nothing to retrain on yet: corrections queue no job.
    owner.surgeries.update(video.surgery_id, auto_retrain_after=1)
    assert owner.corrections.put(video.surgery_id, png_zip({0: box(video)}), "png-zip").retrain_job_id is None


def test_suggestions_need_a_segmentation(owner: Client, video: Video) -> None:
    with pytest.raises(ApiError) as caught:
        owner.corrections.suggested(video.surgery_id, 3)
    assert caught.value.slug == "suggestions-need-segmentation"


def test_suggested_frames_of_the_pipelines_segmentation(pipeline: PipelineRun, pipeline_client: Client) -> None:
    (segmentation, *_) = pipeline_client.segmentations.list(pipeline.surgery_id)
    suggested = pipeline_client.corrections.suggested(pipeline.surgery_id, 3)
    assert 1 <= len(suggested) <= 3
    assert {s.segmentation_id for s in suggested} == {segmentation.id}
    assert len({s.frame for s in suggested}) == len(suggested)
    assert all(0 <= s.frame < 5 and 0.0 <= s.usefulness <= 1.0 and s.reason for s in suggested)
    assert [s.usefulness for s in suggested] == sorted((s.usefulness for s in suggested), reverse=True)


# ---- the command line


@pytest.fixture
def video_cli(capsys: pytest.CaptureFixture[str], server: LiveServer, video: Video) -> Cli:
    return Cli(capsys, server.url, video.token)


@pytest.fixture
def pipeline_cli(capsys: pytest.CaptureFixture[str], server: LiveServer, pipeline: PipelineRun) -> Cli:
    return Cli(capsys, server.url, pipeline.token)


def test_cli_put_list_mask_delete(video_cli: Cli, video: Video, tmp_path: Path) -> None:
    sid = video.surgery_id
    archive = tmp_path / "fixed.zip"
    archive.write_bytes(png_zip({2: box(video), 7: box(video, left=60)}))
    status, out, err = video_cli("corrections", "put", sid, str(archive), "--format", "png-zip")
    assert status == 0 and out == "" and err.strip() == "stored 2 corrections (frames 2, 7)"
    doc = video_cli.json("corrections", "put", sid, str(archive), "-f", "png-zip", "--source", "review 2")
    assert [(c["frame"], c["version"], c["source"]) for c in doc["stored"]] == [(2, 2, "review 2"), (7, 2, "review 2")]
    assert doc["retrain_job_id"] is None

    listed = video_cli.json("corrections", "list", sid)
    assert [(c["frame"], c["version"]) for c in listed] == [(2, 2), (7, 2)]
    status, out, _ = video_cli("corrections", "list", sid)
    assert status == 0 and "review 2" in out and f"{video.arms[0]} {int(box(video).sum())}" in out

    written = video_cli.json("corrections", "mask", sid, "7", "--out", str(tmp_path / "m7.png"))
    assert written == {"path": str(tmp_path / "m7.png"), "bytes": (tmp_path / "m7.png").stat().st_size, "frame": 7}
    assert np.array_equal(decode_png((tmp_path / "m7.png").read_bytes()), box(video, left=60))

    status, _, err = video_cli("corrections", "delete", sid, "7")
    assert status == 0 and "deleted the correction of frame 7" in err
    status, out, err = video_cli("corrections", "delete", sid, "7")
    assert status == 1 and out == "" and "no correction of frame 7" in one_error_line(err)
    assert video_cli.json("corrections", "delete", sid, "2") == {"deleted": {"surgery": sid, "frame": 2}}


def test_cli_refusals_are_the_servers_detail_in_one_line(video_cli: Cli, video: Video, tmp_path: Path) -> None:
    archive = tmp_path / "far.zip"
    archive.write_bytes(png_zip({999: box(video)}))
    status, out, err = video_cli("corrections", "put", video.surgery_id, str(archive), "--format", "png-zip")
    assert status == 1 and out == ""
    assert "1 entry of the png-zip file matches no frame of surgery" in one_error_line(err) and "frame 999" in err
    status, _, err = video_cli("corrections", "suggest", video.surgery_id, "--count", "3")
    assert status == 1 and "has no segmentation" in one_error_line(err)


def test_cli_suggest(pipeline_cli: Cli, pipeline: PipelineRun) -> None:
    doc = pipeline_cli.json("corrections", "suggest", pipeline.surgery_id, "--count", "2")
    assert 1 <= len(doc["items"]) <= 2 and doc["segmentation_id"]
    status, out, err = pipeline_cli("corrections", "suggest", pipeline.surgery_id, "-n", "2")
    assert status == 0 and f"judged on segmentation {doc['segmentation_id']}" in err
    assert all(str(item["frame"]) in out for item in doc["items"])


def test_cli_surgeries_set(video_cli: Cli, video: Video) -> None:
    sid = video.surgery_id
    assert video_cli.json("surgeries", "set", sid, "--auto-retrain-after", "5")["auto_retrain_after"] == 5
    status, _, err = video_cli("surgeries", "set", sid, "--auto-retrain-after", "off")
    assert status == 0 and "no retrain on new corrections" in err
    assert video_cli.json("surgeries", "get", sid)["auto_retrain_after"] is None
    status, _, err = video_cli("surgeries", "set", sid, "--auto-retrain-after", "1")
    assert status == 0 and "retrains by itself after 1 new correction" in err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["corrections", "put", "x", "/nonexistent/c.zip", "--format", "png-zip"], "no file /nonexistent/c.zip"),
        (["corrections", "put", "x", "{file}", "--format", "voc"], "voc"),
        (["corrections", "put", "x", "{file}", "-f", "coco", "--labels", "Grasper"], "--labels: 'Grasper' is not"),
        (["surgeries", "set", "x", "--auto-retrain-after", "0"], "a number of corrections (1 or more) or 'off'"),
        (["surgeries", "set", "x", "--auto-retrain-after", "often"], "not 'often'"),
        (["surgeries", "set", "x"], "--auto-retrain-after"),
        (["corrections", "suggest", "x", "--count", "0"], "--count"),
        (["cvat", "pull", "x", "--cvat-url", "http://127.0.0.1:9", "--task", "1", "--frames", "3-1"], "--frames"),
    ],
)
def test_cli_usage_errors_exit_2(video_cli: Cli, tmp_path: Path, args: list[str], message: str) -> None:
    file = tmp_path / "c.json"
    file.write_text("{}")
    status, out, err = video_cli(*(a.replace("{file}", str(file)) for a in args))
    assert status == 2 and out == ""
    assert message in one_error_line(err)


# ---- what travels: the body, its type and length, the parameters


def test_put_sends_the_file_as_the_body_with_its_type_and_length(tmp_path: Path) -> None:
    answer: dict[str, Any] = {"stored": [], "flagged": [], "retrain_job_id": None}
    with StubServer(lambda r: Reply.json(200, answer)) as stub, Client(stub.url, "t") as client:
        xml = tmp_path / "annotations.xml"
        xml.write_bytes(b"<annotations/>")
        zipped = tmp_path / "task.zip"
        with zipfile.ZipFile(zipped, "w") as archive:
            archive.writestr("annotations.xml", "<annotations/>")
        client.corrections.put("s1", xml, "cvat", labels={"Needle driver": "left"}, source="cvat task 3")
        client.corrections.put("s1", zipped, "cvat")
        client.corrections.put("s1", b"[]", "labelstudio")
    first, second, third = stub.requests
    assert (first.method, first.path) == (
        "PUT", "/v1/surgeries/s1/corrections?format=cvat&labels=Needle+driver%3Aleft&source=cvat+task+3"
    )
    assert first.body == b"<annotations/>" and first.headers["content-type"] == "application/xml"
    assert first.headers["content-length"] == "14" and first.headers["authorization"] == "Bearer t"
    assert second.headers["content-type"] == "application/zip" and second.body == zipped.read_bytes()
    assert (third.path, third.headers["content-type"], third.body) == (
        "/v1/surgeries/s1/corrections?format=labelstudio", "application/json", b"[]"
    )
    with Client("http://127.0.0.1:9") as offline, pytest.raises(ValueError, match="unknown corrections format 'voc'"):
        offline.corrections.put("s1", b"", "voc")


def test_a_put_is_never_repeated() -> None:
    calls: list[Request] = []

    def handle(request: Request) -> Reply:
        calls.append(request)
        return Reply(503, b"busy", content_type="text/plain")

    with StubServer(handle) as stub, Client(stub.url, "t") as client, pytest.raises(ApiError):
        client.corrections.put("s1", b"[]", "labelstudio")
    assert len(calls) == 1


def test_labels_both_ways() -> None:
    assert parse_labels("Needle driver:left, Grasper : right") == {"Needle driver": "left", "Grasper": "right"}
    assert labels_param({"Needle driver": "left", "Grasper": "right"}) == "Needle driver:left,Grasper:right"
    assert labels_param({}) is None and labels_param(None) is None
    for text, message in [("Grasper", "is not LABEL:ARM"), ("a:b:c", "is not LABEL:ARM"), ("a:x,a:y", "given twice")]:
        with pytest.raises(ValueError, match=message):
            parse_labels(text)
    with pytest.raises(ValueError, match="without ',' or ':'"):
        labels_param({"tip, distal": "left"})


def test_frame_set() -> None:
    assert frame_set("0-2,9") == {0, 1, 2, 9}
    assert frame_set([4, 4, 1]) == {1, 4} and frame_set(None) is None
    for bad in ("3-1", "a", "1,,2", "-1"):
        with pytest.raises(ValueError, match="not a frame selection"):
            frame_set(bad)



def test_an_arm_left_empty_where_the_projection_shows_it_is_flagged(
    pipeline: PipelineRun, pipeline_cli: Cli, pipeline_client: Client, tmp_path: Path
) -> None:
    """Every frame the pipeline calibrated, sent with no arm: stored, and flagged where the
    projection at T* shows the arm. (The corrections are deleted again: the pipeline is shared.)"""
    sid = pipeline.surgery_id
    video = pipeline_client.surgeries.get(sid).video
    assert video is not None
    height, width = int(video.info["height"]), int(video.info["width"])
    archive = tmp_path / "empty.zip"
    archive.write_bytes(png_zip({i: np.zeros((height, width), np.uint8) for i in range(5)}))
    try:
        status, _, err = pipeline_cli("corrections", "put", sid, str(archive), "--format", "png-zip")
        assert status == 0 and err.startswith("stored 5 corrections (frames 0, 1, 2, 3, 4); ")
        listed = pipeline_client.corrections.list(sid)
        flagged = [c for c in listed if c.flagged]
        assert flagged and all(c.arms[0].pixels == 0 for c in listed)
        assert f"{len(flagged)} flagged, check" in err
        assert all(f.startswith("left: no pixel of 'left', but the projection at T* shows it over ") for c in flagged
                   for f in c.flags)
    finally:
        for frame in range(5):
            pipeline_client.corrections.delete(sid, frame)

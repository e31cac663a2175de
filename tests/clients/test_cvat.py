"""clients.cvat: the CVAT for images 1.1 XML export, bare or zipped; `push` into a CVAT task."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from cvat_sdk import models
from cvat_sdk.masks import decode_mask

from clients import ApiError, Client
from clients.cli import run
from clients.cvat import CvatError, PushResult, export, push

from .conftest import LiveServer, PipelineRun, TwoArms
from .cvat_stub import CvatStub, CvatTask, parse_as

pytestmark = pytest.mark.slow  # runs a pipeline for its exports


def test_xml_and_zip_hold_the_servers_cvat_export(
    pipeline: PipelineRun, pipeline_client: Client, tmp_path: Path
) -> None:
    reference = httpx.get(
        f"{pipeline_client.base_url}/v1/surgeries/{pipeline.surgery_id}/masks",
        params={"format": "cvat", "frames": "1-3"},
        headers={"Authorization": f"Bearer {pipeline.token}"},
    ).content
    assert reference.startswith(b"<") and b"<annotations" in reference

    xml = export(pipeline_client, pipeline.surgery_id, tmp_path / "cvat.xml", frames="1-3")
    assert xml.read_bytes() == reference

    archive = export(pipeline_client, pipeline.surgery_id, tmp_path / "cvat.ZIP", frames=[1, 2, 3])
    with zipfile.ZipFile(archive) as z:
        assert z.namelist() == ["annotations.xml"]  # at the root, as CVAT's importer looks for it
        assert z.read("annotations.xml") == reference
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cvat.ZIP", "cvat.xml"]


def test_a_refused_export_writes_nothing(client: Client, uploaded: str, tmp_path: Path) -> None:
    for name in ("cvat.zip", "cvat.xml"):
        with pytest.raises(ApiError, match="segment"):
            export(client, uploaded, tmp_path / name)
    assert list(tmp_path.iterdir()) == []


# ---- push: into a task of a CVAT stand-in (tests/clients/cvat_stub.py says why one)


def _task(two_arms: TwoArms, **kw: Any) -> CvatTask:
    args: dict[str, Any] = {"id": 7, "size": two_arms.frame_count, "width": two_arms.width, "height": two_arms.height}
    return CvatTask(**{**args, **kw})


def _push(client: Client, two_arms: TwoArms, cvat: CvatStub, **kw: Any) -> PushResult:
    return push(client, two_arms.surgery_id, cvat_url=cvat.url, task_id=cvat.task.id, access_token="pat-1", **kw)


def _decoded(task: CvatTask, two_arms: TwoArms, source: str = "auto") -> dict[tuple[int, str], Any]:
    """The task's masks of the arms' labels and `source`, decoded by cvat-sdk's own decoder:
    (frame, label) -> bool (H, W)."""
    names = {int(label.id): str(label.name) for label in task.labels}
    out = {}
    for shape in task.shapes:
        if shape.source == source and names[int(shape.label_id)] in two_arms.labels:
            key = (int(shape.frame), names[int(shape.label_id)])
            assert key not in out, f"two masks of {key}"
            out[key] = decode_mask(shape.points, image_width=two_arms.width, image_height=two_arms.height)
    return out


def _truth(two_arms: TwoArms, frames: Any = range(5)) -> dict[tuple[int, str], Any]:
    return {
        (i, name): two_arms.label_maps[i] == k + 1
        for i in frames
        for k, name in enumerate(two_arms.labels)
        if (two_arms.label_maps[i] == k + 1).any()
    }


def test_push_creates_the_mask_labels_and_masks_pixel_for_pixel(server: LiveServer, two_arms: TwoArms) -> None:
    with Client(server.url, two_arms.token) as client, CvatStub(_task(two_arms)) as cvat:
        result = _push(client, two_arms, cvat)
    assert cvat.invalid == []
    assert result == PushResult(7, frames=5, shapes_created=9, shapes_removed=0, labels_created=["left", "right"])
    # The labels: one PATCH of the task, a request CVAT's schema takes, mask labels in the arms' order.
    (patch,) = cvat.patches("/api/tasks/7")
    labels = parse_as(models.PatchedTaskWriteRequest, patch.json()).labels
    assert [(lb.name, str(lb.type), lb.color) for lb in labels] == [
        ("left", "mask", "#ff0000"), ("right", "mask", "#0000ff")
    ]
    # The shapes: LabeledShapeRequests of type mask, frame n -> CVAT frame n, decoding to our masks exactly.
    (create,) = cvat.patches("/api/tasks/7/annotations/")
    shapes = parse_as(models.PatchedLabeledDataRequest, create.json()).shapes
    assert {(str(s.type), s.source, s.occluded) for s in shapes} == {("mask", "auto", False)}
    decoded = _decoded(cvat.task, two_arms)
    truth = _truth(two_arms)
    assert sorted(decoded) == sorted(truth)  # right is absent from frame 3: no shape there
    for key, mask in truth.items():
        assert np.array_equal(decoded[key], mask), key
    assert decoded[(0, "left")][0, 0]  # the crop starts on the tool: the leading 0 run survives
    # A personal access token goes as CVAT's Authorization header, on every call.
    assert {r.headers.get("authorization") for r in cvat.requests} == {"Bearer pat-1"}


def test_a_second_push_replaces_the_first_and_keeps_the_labellers_shapes(
    server: LiveServer, two_arms: TwoArms
) -> None:
    task = _task(two_arms)
    left = task.add_label("left", "mask", "#123456")  # already there: kept, not recreated
    other = task.add_label("instrument tip", "any")
    manual = task.add_shape(left, 1, "manual")
    edited = task.add_shape(left, 2, "semi-auto")
    foreign = task.add_shape(other, 2, "auto")
    outside = task.add_shape(left, 20, "auto")  # a frame this push does not touch
    with Client(server.url, two_arms.token) as client, CvatStub(task) as cvat:
        first = _push(client, two_arms, cvat)
        ours = {s.id for s in cvat.task.shapes if s.id not in (manual, edited, foreign, outside)}
        second = _push(client, two_arms, cvat)
        partial = _push(client, two_arms, cvat, frames="1-2")
    assert cvat.invalid == []
    assert first.labels_created == ["right"] and second.labels_created == []
    assert (first.shapes_removed, second.shapes_removed, partial.shapes_removed) == (0, 9, 4)
    assert partial.shapes_created == 4 and partial.frames == 2
    kept = {s.id for s in cvat.task.shapes}
    assert {manual, edited, foreign, outside} <= kept and not ours & kept
    decoded = _decoded(cvat.task, two_arms)
    assert sorted(decoded) == sorted(_truth(two_arms) | {(20, "left"): None})
    for key, mask in _truth(two_arms).items():
        assert np.array_equal(decoded[key], mask), key
    # The deletions are PATCH ?action=delete of shapes as CVAT's schema has them.
    deletes = [r for r in cvat.patches("/api/tasks/7/annotations/") if "action=delete" in r.path]
    assert len(deletes) == 2
    assert all(parse_as(models.PatchedLabeledDataRequest, r.json()).shapes for r in deletes)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"size": 29}, r"CVAT task 7 has 29 frames but surgery .*'s video has 30: make the task from the surgery's"),
        ({"width": 380}, r"CVAT task 7's frame 0 is 380x.* but the video's frames are"),
        (
            {"chunk_type": "imageset", "image_names": [f"img_{i:03d}.jpg" for i in range(30)]},
            "CVAT task 7's frame 0 is the image 'img_000.jpg', not frame_000000",
        ),
    ],
)
def test_a_task_not_made_from_the_video_is_refused_before_anything_changes(
    server: LiveServer, two_arms: TwoArms, change: dict[str, Any], message: str
) -> None:
    with (
        Client(server.url, two_arms.token) as client,
        CvatStub(_task(two_arms, **change)) as cvat,
        pytest.raises(CvatError, match=message),
    ):
        _push(client, two_arms, cvat)
    assert {r.method for r in cvat.requests} == {"GET"}
    assert cvat.task.labels == [] and cvat.task.shapes == []


def test_a_task_of_frame_images_takes_the_masks(server: LiveServer, two_arms: TwoArms) -> None:
    names = [f"frame_{i:06d}.jpg" for i in range(two_arms.frame_count)]
    with (
        Client(server.url, two_arms.token) as client,
        CvatStub(_task(two_arms, chunk_type="imageset", image_names=names)) as cvat,
    ):
        assert _push(client, two_arms, cvat).shapes_created == 9
    assert cvat.invalid == []


def test_a_label_of_another_type_is_refused(server: LiveServer, two_arms: TwoArms) -> None:
    task = _task(two_arms)
    task.add_label("right", "rectangle")
    with (
        Client(server.url, two_arms.token) as client,
        CvatStub(task) as cvat,
        pytest.raises(CvatError, match="label 'right' is of type 'rectangle'; the masks need a label of type mask"),
    ):
        _push(client, two_arms, cvat)
    assert {r.method for r in cvat.requests} == {"GET"}


def test_labels_of_a_task_in_a_project_are_the_projects(server: LiveServer, two_arms: TwoArms) -> None:
    with Client(server.url, two_arms.token) as client, CvatStub(_task(two_arms, project_id=3)) as cvat:
        result = _push(client, two_arms, cvat)
    assert cvat.invalid == [] and result.labels_created == ["left", "right"]
    (patch,) = cvat.patches("/api/projects/3")
    assert [lb.name for lb in parse_as(models.PatchedProjectWriteRequest, patch.json()).labels] == ["left", "right"]
    assert cvat.patches("/api/tasks/7") == []


def test_a_refused_batch_takes_back_the_batches_before_it(server: LiveServer, two_arms: TwoArms) -> None:
    task = _task(two_arms)
    task.add_label("left")
    task.add_label("right")
    earlier = task.add_shape(int(task.labels[0].id), 0, "auto")
    with (
        Client(server.url, two_arms.token) as client,
        CvatStub(task, refuse_create_after=2) as cvat,
        pytest.raises(CvatError, match=r"CVAT at .* answered 400 .*refused for the test"),
    ):
        _push(client, two_arms, cvat, batch_shapes=2)
    assert cvat.creates == 2  # two batches went in, the third was refused
    assert [s.id for s in cvat.task.shapes] == [earlier]  # ... and the two were deleted again


def test_push_logs_in_with_a_user_and_password(server: LiveServer, two_arms: TwoArms) -> None:
    with Client(server.url, two_arms.token) as client, CvatStub(_task(two_arms)) as cvat:
        push(client, two_arms.surgery_id, cvat_url=cvat.url, task_id=7, user="ann", password="secret")
    assert [(lg.username, lg.password) for lg in cvat.logins] == [("ann", "secret")]
    after = [r for r in cvat.requests if r.path != "/api/auth/login"]
    assert all("sessionid=s1" in r.headers.get("cookie", "") for r in after)
    assert all(r.headers.get("x-csrftoken") == "c1" for r in after if r.method == "PATCH")


def test_cli_push_and_its_errors(
    server: LiveServer, two_arms: TwoArms, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CVAT_ACCESS_TOKEN", "pat-2")
    base = ["--url", server.url, "--token", two_arms.token, "cvat", "push", two_arms.surgery_id]
    with CvatStub(_task(two_arms)) as cvat:
        assert run([*base, "--cvat-url", cvat.url, "--task", "7", "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        assert doc == {"task_id": 7, "frames": 5, "shapes_created": 9, "shapes_removed": 0,
                       "labels_created": ["left", "right"]}
        assert run([*base, "--cvat-url", cvat.url, "--task", "7"]) == 0
        assert "CVAT task 7: 9 masks on 5 frames, 9 earlier ones removed" in capsys.readouterr().err
        assert run([*base, "--cvat-url", cvat.url, "--task", "8"]) == 1
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err.startswith("error: CVAT at ") and "answered 404" in captured.err
    monkeypatch.delenv("CVAT_ACCESS_TOKEN")
    assert run([*base, "--cvat-url", "http://127.0.0.1:9", "--task", "7"]) == 1
    assert "error: no CVAT credentials" in capsys.readouterr().err
    assert run([*base, "--cvat-url", "http://127.0.0.1:9", "--task", "7", "--cvat-token", "x"]) == 1
    assert "error: cannot reach CVAT at http://127.0.0.1:9" in capsys.readouterr().err
    assert run([*base, "--cvat-url", "ftp://cvat", "--task", "7", "--cvat-token", "x"]) == 1
    assert "error: CVAT's address 'ftp://cvat': Invalid url schema 'ftp'" in capsys.readouterr().err

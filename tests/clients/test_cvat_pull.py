"""clients.cvat.pull and `ssts-client cvat pull`: a CVAT task's annotations, exported through
cvat-sdk by the CVAT stand-in (tests/clients/cvat_stub.py says why one) and stored by the real
server as the surgery's corrections, pixel for pixel."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from cvat_sdk.masks import encode_mask
from numpy.typing import NDArray

from clients import ApiError, Client
from clients.cli import run
from clients.cvat import EXPORT_FORMAT, CvatError, PullResult, pull, push
from ssts_engine.io import decode_png
from ssts_engine.synth import SyntheticSurgeryFiles

from ..server.exports.conftest import build_mask, save_segmentation
from .conftest import LiveServer
from .cvat_stub import CvatStub, CvatTask
from .test_corrections import two_arms


@dataclass(frozen=True)
class Segmented:
    """A two-arm surgery of its own, its video uploaded, and a segmentation of frames 0-4 saved
    as label maps (1 left, 2 right), kept here as the truth."""

    token: str
    surgery_id: str
    label_maps: dict[int, NDArray[np.uint8]]
    width: int
    height: int
    frame_count: int


@pytest.fixture
def segmented(server: LiveServer, synthetic: SyntheticSurgeryFiles, description: dict[str, Any]) -> Segmented:
    token = server.token()
    with Client(server.url, token) as client:
        surgery = client.surgeries.create(two_arms(description))
        video = client.surgeries.upload_video(surgery.id, synthetic.video)
    height, width = int(video.info["height"]), int(video.info["width"])
    maps = {}
    for i in range(5):
        label_map = build_mask(i, height, width).astype(np.uint8)
        label_map[3 * height // 4 : 3 * height // 4 + 20, 10 + 5 * i : 60 + 5 * i] = 2
        maps[i] = label_map
    save_segmentation(server.runtime, surgery.id, maps, encoding="arms")
    return Segmented(token, surgery.id, maps, width, height, int(video.info["frame_count"]))


def _task(segmented: Segmented, **kw: Any) -> CvatTask:
    size = {"size": segmented.frame_count, "width": segmented.width, "height": segmented.height}
    return CvatTask(**{"id": 7, **size, **kw})


def _pull(client: Client, segmented: Segmented, cvat: CvatStub, **kw: Any) -> PullResult:
    return pull(client, segmented.surgery_id, cvat_url=cvat.url, task_id=cvat.task.id, access_token="pat-1", **kw)


def _label_id(task: CvatTask, name: str) -> int:
    (label,) = [lb for lb in task.labels if lb.name == name]
    return int(label.id)


def _reshape(task: CvatTask, frame: int, label: str, mask: NDArray[np.bool_]) -> None:
    """What a labeller's brush does to a pushed mask: new points, and CVAT marks it semi-auto."""
    (shape,) = [s for s in task.shapes if s.frame == frame and s.label_id == _label_id(task, label)]
    shape.points = [float(v) for v in encode_mask(mask)]
    shape.source = "semi-auto"


def _draw(task: CvatTask, frame: int, label: str, mask: NDArray[np.bool_]) -> None:
    task.add_shape(_label_id(task, label), frame, "manual", [float(v) for v in encode_mask(mask)])


def test_pull_stores_the_frames_a_labeller_changed_pixel_for_pixel(server: LiveServer, segmented: Segmented) -> None:
    truth = segmented.label_maps
    fixed_left = truth[2] == 1
    fixed_left[100:140, 30:90] = True  # the labeller widens the arm...
    fixed_left[: segmented.height // 2, :] &= False  # ... and takes out what the network saw above the middle
    drawn_right = np.zeros((segmented.height, segmented.width), dtype=bool)
    drawn_right[10:40, 300:360] = True  # on frame 3 the network missed the right arm
    with Client(server.url, segmented.token) as client, CvatStub(_task(segmented)) as cvat:
        push(client, segmented.surgery_id, cvat_url=cvat.url, task_id=7, access_token="pat-1")
        _reshape(cvat.task, 2, "left", fixed_left)
        _draw(cvat.task, 3, "right", drawn_right)
        result = _pull(client, segmented, cvat)
        stored = client.corrections.list(segmented.surgery_id)
        masks = {c.frame: decode_png(client.corrections.mask(segmented.surgery_id, c.frame)) for c in stored}
    assert cvat.invalid == []
    # CVAT was asked for its CVAT for images 1.1 export, without images, downloaded here.
    assert cvat.exports == [{"format": EXPORT_FORMAT, "save_images": "False", "location": "local"}]
    # CVAT exports all 30 frames; the frames sent are those a labeller drew or reshaped on.
    assert (result.frames_exported, result.frames_sent) == (30, [2, 3])
    assert result.corrections is not None and [c.frame for c in result.corrections.stored] == [2, 3]
    assert [(c.frame, c.version, c.source) for c in stored] == [
        (2, 1, f"cvat {cvat.url}/tasks/7"), (3, 1, f"cvat {cvat.url}/tasks/7")
    ]
    # A frame goes whole: what the labeller changed, and the pushed masks they left as they were.
    expected_2 = np.where(fixed_left, 1, np.where(truth[2] == 2, 2, 0)).astype(np.uint8)
    expected_3 = truth[3].copy()
    expected_3[drawn_right] = 2
    assert np.array_equal(masks[2], expected_2) and np.array_equal(masks[3], expected_3)
    assert [(a.name, a.pixels) for a in stored[0].arms] == [
        ("left", int(fixed_left.sum())), ("right", int((expected_2 == 2).sum()))
    ]


def test_frames_sends_those_frames_as_cvat_has_them(server: LiveServer, segmented: Segmented) -> None:
    with Client(server.url, segmented.token) as client, CvatStub(_task(segmented)) as cvat:
        push(client, segmented.surgery_id, cvat_url=cvat.url, task_id=7, access_token="pat-1")
        untouched = _pull(client, segmented, cvat)
        assert (untouched.frames_sent, untouched.corrections) == ([], None)  # nothing a labeller did: nothing sent
        assert client.corrections.list(segmented.surgery_id) == []
        accepted = _pull(client, segmented, cvat, frames="0,4-5")
        assert accepted.frames_sent == [0, 4, 5]
        # Frame 5 holds no mask: in a tool's export that is a frame nobody corrected, and the server leaves it out.
        assert accepted.corrections is not None and [c.frame for c in accepted.corrections.stored] == [0, 4]
        masks = {f: decode_png(client.corrections.mask(segmented.surgery_id, f)) for f in (0, 4)}
    assert np.array_equal(masks[0], segmented.label_maps[0]) and np.array_equal(masks[4], segmented.label_maps[4])


def test_the_servers_refusal_and_a_labels_mapping(server: LiveServer, segmented: Segmented) -> None:
    task = _task(segmented)
    tip = task.add_label("instrument tip", "any")
    spot = np.zeros((segmented.height, segmented.width), dtype=bool)
    spot[200:220, 200:260] = True
    task.add_shape(tip, 6, "manual", [float(v) for v in encode_mask(spot)])
    with Client(server.url, segmented.token) as client, CvatStub(task) as cvat:
        with pytest.raises(ApiError) as caught:
            _pull(client, segmented, cvat)
        assert caught.value.slug == "corrections-unknown-labels" and "'instrument tip' name no arm" in str(caught.value)
        assert client.corrections.list(segmented.surgery_id) == []
        result = _pull(client, segmented, cvat, labels={"instrument tip": "right"}, source="review 1")
        (stored,) = client.corrections.list(segmented.surgery_id)
        mask = decode_png(client.corrections.mask(segmented.surgery_id, 6))
    assert result.frames_sent == [6] and (stored.frame, stored.source) == (6, "review 1")
    assert np.array_equal(mask, spot.astype(np.uint8) * 2)


def test_a_task_not_made_from_the_video_is_refused_before_its_export(
    server: LiveServer, segmented: Segmented
) -> None:
    with (
        Client(server.url, segmented.token) as client,
        CvatStub(_task(segmented, size=29)) as cvat,
        pytest.raises(CvatError, match=r"CVAT task 7 has 29 frames but surgery .*'s video has 30"),
    ):
        _pull(client, segmented, cvat)
    assert cvat.exports == [] and {r.method for r in cvat.requests} == {"GET"}


def test_a_failed_export_is_cvats_message(server: LiveServer, segmented: Segmented) -> None:
    with (
        Client(server.url, segmented.token) as client,
        CvatStub(_task(segmented), fail_export="disk full on the CVAT server") as cvat,
        pytest.raises(CvatError, match=r"CVAT at .* failed \(task 7, exporting .*\): disk full on the CVAT server"),
    ):
        _pull(client, segmented, cvat)


@pytest.mark.slow  # a push and four pulls
def test_cli_pull(
    server: LiveServer, segmented: Segmented, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CVAT_ACCESS_TOKEN", "pat-2")
    base = ["--url", server.url, "--token", segmented.token, "cvat", "pull", segmented.surgery_id]
    fixed = segmented.label_maps[1] == 1
    fixed[50:80, 50:80] = True
    with Client(server.url, segmented.token) as client, CvatStub(_task(segmented)) as cvat:
        push(client, segmented.surgery_id, cvat_url=cvat.url, task_id=7, access_token="pat-1")
        assert run([*base, "--cvat-url", cvat.url, "--task", "7"]) == 0
        assert "CVAT task 7: no frame with a shape a labeller drew or reshaped (of 30): nothing sent" in (
            capsys.readouterr().err
        )
        _reshape(cvat.task, 1, "left", fixed)
        assert run([*base, "--cvat-url", cvat.url, "--task", "7", "--json"]) == 0
        doc = json.loads(capsys.readouterr().out)
        assert (doc["task_id"], doc["frames_exported"], doc["frames_sent"]) == (7, 30, [1])
        assert [c["frame"] for c in doc["stored"]] == [1] and doc["retrain_job_id"] is None
        assert run([*base, "--cvat-url", cvat.url, "--task", "7"]) == 0
        assert "CVAT task 7: sent 1 frame of 30; stored 1 correction (frame 1)" in capsys.readouterr().err
        assert {r.headers.get("authorization") for r in cvat.requests} == {"Bearer pat-1", "Bearer pat-2"}
        assert run([*base, "--cvat-url", cvat.url, "--task", "8"]) == 1
        captured = capsys.readouterr()
        assert captured.out == "" and captured.err.startswith("error: CVAT at ") and "answered 404" in captured.err
    assert run([*base, "--cvat-url", "http://127.0.0.1:9", "--task", "7"]) == 1
    assert "error: cannot reach CVAT at http://127.0.0.1:9" in capsys.readouterr().err

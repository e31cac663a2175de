"""clients.cvat_function: the auto-annotation function cvat-cli loads, against the real server.

`detect`'s shapes go through the SDK's own check of a function's output, the one
`cvat_sdk.auto_annotation.annotate_task` (which `cvat-cli task auto-annotate` runs) applies
before uploading, and their points are decoded by `cvat_sdk.masks.decode_mask`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import PIL.Image
import pytest
from cvat_cli.__main__ import main as cvat_cli_main
from cvat_sdk import models
from cvat_sdk.auto_annotation import BadFunctionError
from cvat_sdk.auto_annotation.driver import _AnnotationMapper
from cvat_sdk.masks import decode_mask

from clients import ClientError
from clients._cvat_masks import frame_index
from clients.cvat_function import create

from .conftest import LiveServer, TwoArms
from .cvat_stub import CvatStub, CvatTask


@dataclass(frozen=True)
class Context:
    """What cvat-sdk's driver hands `detect` (a DetectionFunctionContext)."""

    frame_name: str
    conf_threshold: float | None = None
    conv_mask_to_poly: bool = False


@pytest.fixture
def function(server: LiveServer, two_arms: TwoArms, monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setenv("SSTS_TOKEN", two_arms.token)
    return create(surgery=two_arms.surgery_id, ssts_url=server.url)


def _image(two_arms: TwoArms) -> PIL.Image.Image:
    return PIL.Image.new("RGB", (two_arms.width, two_arms.height))


def _task_labels() -> list[Any]:
    """A task's labels as CVAT lists them: the arms', of type mask, with the task's own ids."""
    return [
        models.Label._from_openapi_data(name=name, id=40 + k, type="mask", attributes=[], sublabels=[])
        for k, name in enumerate(["left", "right"])
    ]


def test_spec_has_one_mask_label_per_arm(function: Any, two_arms: TwoArms) -> None:
    labels = function.spec.labels
    assert [(lb.name, lb.id, str(lb.type), lb.color) for lb in labels] == [
        ("left", 0, "mask", "#ff0000"),
        ("right", 1, "mask", "#0000ff"),
    ]
    assert function.segmentation_id == two_arms.segmentation_id


@pytest.mark.parametrize("frame", [0, 2, 3])
def test_detect_answers_the_frames_masks_as_the_sdk_checks_and_decodes_them(
    function: Any, two_arms: TwoArms, frame: int
) -> None:
    shapes = function.detect(Context(f"frame_{frame:06d}.jpg"), _image(two_arms))
    mapper = _AnnotationMapper(
        logging.getLogger("test"),
        function.spec.labels,
        _task_labels(),
        allow_unmatched_labels=False,
        conv_mask_to_poly=False,
    )
    tags, remapped = mapper.validate_and_remap(shapes, frame)
    assert tags == [] and len(remapped) == len(shapes)
    decoded = {
        int(s.label_id): decode_mask(s.points, image_width=two_arms.width, image_height=two_arms.height)
        for s in remapped
    }
    truth = {40 + k: two_arms.label_maps[frame] == k + 1 for k in range(2)}
    truth = {label_id: mask for label_id, mask in truth.items() if mask.any()}  # right is absent from frame 3
    assert sorted(decoded) == sorted(truth)
    for label_id, mask in truth.items():
        assert np.array_equal(decoded[label_id], mask), label_id
    assert {(s.frame, s.source, str(s.type)) for s in remapped} == {(frame, "auto", "mask")}


def test_frames_are_told_by_their_names() -> None:
    assert [frame_index(n) for n in ("frame_000042.jpg", "frame_000042", "images/frame_000007.PNG")] == [42, 42, 7]
    assert [frame_index(n) for n in ("op.mp4", "frame_.jpg", "img_000001.jpg", "frame_000001.jpg.bak")] == [None] * 4


def test_detect_refuses_what_it_cannot_answer(function: Any, two_arms: TwoArms) -> None:
    with pytest.raises(ClientError, match=r"'op\.mp4' is not named frame_NNNNNN"):
        function.detect(Context("op.mp4"), _image(two_arms))
    small = PIL.Image.new("RGB", (two_arms.width // 2, two_arms.height // 2))
    with pytest.raises(ClientError, match=r"is \d+x\d+ but frame 1 of surgery .* is"):
        function.detect(Context("frame_000001.jpg"), small)
    with pytest.raises(ClientError, match=r"frame 9 is not in segmentation .* skip_unsegmented=bool:true"):
        function.detect(Context("frame_000009.jpg"), _image(two_arms))
    with pytest.raises(BadFunctionError, match="masks only"):
        function.detect(Context("frame_000001.jpg", conv_mask_to_poly=True), _image(two_arms))


def test_create_takes_cvat_clis_parameters(
    server: LiveServer, two_arms: TwoArms, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("SSTS_TOKEN", raising=False)
    with pytest.raises(ClientError, match="set SSTS_TOKEN"):
        create(surgery=two_arms.surgery_id, ssts_url=server.url)
    monkeypatch.setenv("SSTS_TOKEN", two_arms.token)
    with pytest.raises(ClientError, match="has no segmentation nope"):
        create(surgery=two_arms.surgery_id, ssts_url=server.url, segmentation="nope")
    skipping = create(
        surgery=two_arms.surgery_id, ssts_url=server.url, segmentation=two_arms.segmentation_id, skip_unsegmented=True
    )
    assert skipping.detect(Context("frame_000009.jpg"), _image(two_arms)) == []


def test_cvat_cli_auto_annotate_with_the_function_module(
    server: LiveServer, two_arms: TwoArms, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """The documented command, run by cvat-cli's own `main` against the CVAT stand-in: cvat-cli
    loads the module, passes the -p parameters to `create`, reads the task's frames from its
    chunks (images named frame_NNNNNN.jpg), and uploads what `detect` answered."""
    monkeypatch.setenv("SSTS_TOKEN", two_arms.token)
    monkeypatch.setenv("CVAT_ACCESS_TOKEN", "pat-3")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))  # cvat-sdk's cache of the task's chunks
    names = [f"frame_{i:06d}.jpg" for i in range(two_arms.frame_count)]
    task = CvatTask(7, two_arms.frame_count, two_arms.width, two_arms.height, "imageset", names)
    for name in two_arms.labels:
        task.add_label(name)
    with CvatStub(task) as cvat:
        status = cvat_cli_main([
            "--server-host", cvat.url, "task", "auto-annotate", "7",
            "--function-module", "clients.cvat_function",
            "-p", f"surgery=str:{two_arms.surgery_id}", "-p", f"ssts_url=str:{server.url}",
            "-p", "skip_unsegmented=bool:true",
        ])  # fmt: skip
    assert status == 0 and cvat.invalid == []
    names_by_id = {int(lb.id): str(lb.name) for lb in task.labels}
    decoded = {
        (int(s.frame), names_by_id[int(s.label_id)]): decode_mask(
            s.points, image_width=two_arms.width, image_height=two_arms.height
        )
        for s in task.shapes
    }
    truth = {
        (i, name): two_arms.label_maps[i] == k + 1
        for i in range(5)
        for k, name in enumerate(two_arms.labels)
        if (two_arms.label_maps[i] == k + 1).any()
    }
    assert sorted(decoded) == sorted(truth)  # frames 5-29 are not segmented: skipped, left empty
    for key, mask in truth.items():
        assert np.array_equal(decoded[key], mask), key
    assert {s.source for s in task.shapes} == {"auto"}

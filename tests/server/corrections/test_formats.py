"""The corrections decoders: our own exports decoded back pixel for pixel, files the tools' own
code wrote (pycocotools, Label Studio's converter, CVAT's SDK, datumaro), and every refusal."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import uuid
import zipfile
from collections.abc import Callable
from itertools import groupby
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from cvat_sdk.masks import encode_mask
from label_studio_converter.brush import decode_rle, encode_rle, mask2rle
from numpy.typing import NDArray
from pycocotools import mask as coco_mask

from server.corrections import formats
from server.corrections.errors import (
    CorrectionsDuplicateFrames,
    CorrectionsFormatUnknown,
    CorrectionsUnknownLabels,
    CorrectionsUnmatched,
    CorrectionsUnreadable,
    CorrectionsWrongSize,
)
from server.corrections.formats import (
    FORMATS,
    CorrectionTarget,
    DecodedFrame,
    decode_corrections,
    decode_labelstudio_task,
    labelstudio_brush_mask,
    latest_annotation,
)
from server.errors import ProblemError
from server.exports import service
from server.exports.cvat_formats import cvat_mask_zip, cvat_video_xml
from server.exports.store import SegmentationEncodings, encode_frame
from ssts_engine.io import encode_mask_png, encode_png

WIDTH, HEIGHT, FRAME_COUNT = 64, 48, 20
ARMS = ("left", "right")
SURGERY = uuid.UUID("3f0c2a64-7a51-4a8e-9f7e-0d7f0c1b2a33")
FRAMES = (0, 3, 7, 12)  # 7 shows no tool
REPO = Path(__file__).resolve().parents[3]
DATUMARO_PYTHON = REPO / ".venv-datumaro" / "bin" / "python"
WRITER = Path(__file__).with_name("datumaro_writer.py")
TRIANGLE = [4.0, 3.0, 30.0, 5.0, 12.0, 25.0]  # a polygon of datumaro's cvat export
LabelMap = NDArray[np.uint8]


def label_map(frame: int, arms: int = 2) -> LabelMap:
    """A known label map per frame: a moving box (arm 1) and a disc (arm 2, when there are two);
    frame 0's box touches the corner, frame 12 has many short runs, frame 7 is empty."""
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH]
    out = np.zeros((HEIGHT, WIDTH), dtype=np.uint8)
    if frame == 7:
        return out
    out[(abs(yy - HEIGHT // 2) < 8) & (abs(xx - (12 + 2 * frame)) < 7)] = 1
    if arms > 1 and frame != 3:
        out[(yy - 14) ** 2 + (xx - 44) ** 2 < 81] = 2
    if frame == 0:
        out[:4, :6] = 1
    if frame == 12:
        out[::3, ::5] = 0
    return out


def maps(arms: int = 2, frames: tuple[int, ...] = FRAMES) -> dict[int, LabelMap]:
    return {i: label_map(i, arms) for i in frames}


def target(arms: tuple[str, ...] = ARMS, **kwargs: Any) -> CorrectionTarget:
    return CorrectionTarget(SURGERY, FRAME_COUNT, WIDTH, HEIGHT, arms, **kwargs)


def encodings(label_maps: dict[int, LabelMap], labels: tuple[str, ...] = ARMS) -> SegmentationEncodings:
    frames = {
        i: encode_frame(
            i, encode_mask_png(m), [m == value for value in range(1, len(labels) + 1)], 0.5, i / 25,
        )
        for i, m in label_maps.items()
    }
    return SegmentationEncodings(uuid.uuid4(), 1, None, WIDTH, HEIGHT, labels, frames)


def decoded(fmt: str, body: bytes, where: CorrectionTarget | None = None) -> dict[int, LabelMap]:
    frames = decode_corrections(fmt, body, where or target())
    assert [f.frame for f in frames] == sorted(f.frame for f in frames)
    for f in frames:
        assert f.labels.dtype == np.uint8 and f.labels.shape == (HEIGHT, WIDTH) and f.entry
    return {f.frame: f.labels for f in frames}


def assert_same(got: dict[int, LabelMap], expected: dict[int, LabelMap]) -> None:
    assert sorted(got) == sorted(expected)
    for i, labels in expected.items():
        assert np.array_equal(got[i], labels), (i, np.argwhere(got[i] != labels)[:5])


def refused(
    error: type[ProblemError], fmt: str, body: bytes, *fragments: str, where: CorrectionTarget | None = None
) -> ProblemError:
    """decode_corrections raises `error`, with its status, its detail naming each fragment."""
    with pytest.raises(error) as raised:
        decode_corrections(fmt, body, where or target())
    problem = raised.value.to_problem()
    assert problem["status"] == error.status and problem["type"] == f"/problems/{error.slug}"
    for fragment in fragments:
        assert fragment in problem["detail"], (fragment, problem["detail"])
    return raised.value


def zipped(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def _frames(enc: SegmentationEncodings) -> list[int]:
    return sorted(enc.frames)


# Our own exports, decoded back.

EXPORTS: dict[str, tuple[str, Callable[[SegmentationEncodings], bytes]]] = {
    "coco": ("coco", lambda enc: service._coco(enc, _frames(enc), SURGERY)),
    "labelstudio": ("labelstudio", lambda enc: service._labelstudio(enc, _frames(enc), SURGERY, "http://x", None)),
    "cvat": ("cvat", lambda enc: service._cvat(enc, _frames(enc), SURGERY)),
    "cvat-zip": ("cvat", lambda enc: zipped({"task/annotations.xml": service._cvat(enc, _frames(enc), SURGERY)})),
    "cvat-video": ("cvat", lambda enc: cvat_video_xml(enc, _frames(enc), SURGERY, FRAME_COUNT)),
    "cvat-mask": ("cvat-mask", lambda enc: cvat_mask_zip(enc, _frames(enc))),
}


@pytest.mark.parametrize("export", sorted(EXPORTS))
def test_our_exports_decode_to_their_label_maps(export: str) -> None:
    fmt, write = EXPORTS[export]
    expected = maps()
    body = write(encodings(expected))
    if export == "labelstudio":  # the export carries predictions; a labeller's export, annotations
        tasks = json.loads(body)
        for task in tasks:
            task["annotations"] = [{"id": 1, "result": task.pop("predictions")[0]["result"]}]
        body = json.dumps(tasks).encode()
    assert_same(decoded(fmt, body), expected)


def test_our_png_zip_of_a_one_arm_surgery_decodes_its_masks() -> None:
    """Our png-zip holds the 0/255 union: the arm of a one-arm surgery, and nothing more."""
    expected = maps(arms=1)
    enc = encodings(expected, ("tool",))
    body = service._png_zip(enc, _frames(enc), FRAME_COUNT)
    assert_same(decoded("png-zip", body, target(("psm1",))), expected)
    refused(CorrectionsUnknownLabels, "png-zip", body, "value 255", "left, right")


def test_a_png_zip_of_label_maps_decodes_as_it_is() -> None:
    expected = maps()
    names = {0: "00000.png", 3: "frames/frame_000003.png", 7: "7.PNG", 12: "000000012.png"}
    body = zipped({
        **{names[i]: encode_png(m) for i, m in expected.items()},
        "frames.json": b"{}", "__MACOSX/._00000.png": b"junk", "README.txt": b"not a frame",
    })
    assert_same(decoded("png-zip", body), expected)


def test_the_labels_are_matched_to_arms_by_name_mapping_and_tool() -> None:
    expected = maps()
    enc = encodings(expected, ("LEFT", "Right"))  # any case
    assert_same(decoded("cvat", service._cvat(enc, _frames(enc), SURGERY)), expected)
    enc = encodings(expected, ("Grasper", "Needle driver"))
    body = service._coco(enc, _frames(enc), SURGERY)
    mapping = {"Grasper": "left", "needle driver": "right"}  # the mapping's labels in any case too
    assert_same(decoded("coco", body, target(labels=mapping)), expected)
    one = maps(arms=1)
    enc = encodings(one, ("tool",))
    assert_same(decoded("coco", service._coco(enc, _frames(enc), SURGERY), target(("psm1",))), one)


# Files the tools' own code wrote.


def coco_doc(images: list[dict[str, Any]], annotations: list[dict[str, Any]], names: tuple[str, ...] = ARMS,
             ) -> bytes:
    categories = [{"id": k + 10, "name": name} for k, name in enumerate(names)]
    return json.dumps({"images": images, "annotations": annotations, "categories": categories}).encode()


def uncompressed_counts(mask: NDArray[np.bool_]) -> list[int]:
    """COCO's uncompressed RLE: runs over the column-major pixels, background first."""
    runs = [(bool(value), len(list(group))) for value, group in groupby(mask.ravel(order="F").tolist())]
    return ([0] if runs[0][0] else []) + [n for _, n in runs]


def test_coco_of_pycocotools_rles_and_polygons() -> None:
    """CVAT's and Label Studio's COCO: 1-based ids, file names, compressed and uncompressed RLE,
    polygons; the tools list every image of a task, and those without a mask nobody labelled."""
    a, b = label_map(0), label_map(12)
    square = [10.0, 10.0, 20.0, 10.0, 20.0, 20.0, 10.0, 20.0]
    triangle = [30.5, 2.0, 60.0, 30.25, 35.0, 44.0]
    compressed = coco_mask.encode(np.asfortranarray(a == 1, dtype=np.uint8))
    images = [
        {"id": 1, "file_name": "frame_000000.jpg", "width": WIDTH, "height": HEIGHT},
        {"id": 2, "file_name": "images/default/frame_000012.PNG", "width": WIDTH, "height": HEIGHT},
        {"id": 3, "file_name": "upload/4f2a9c-frame_000005.jpg", "width": WIDTH, "height": HEIGHT},
        {"id": 4, "file_name": "frame_000006.jpg", "width": WIDTH, "height": HEIGHT},  # not labelled: skipped
        {"id": 5, "file_name": "cat.jpg", "width": WIDTH, "height": HEIGHT},  # not labelled: skipped
    ]
    annotations = [
        {"id": 1, "image_id": 1, "category_id": 10, "iscrowd": 1,
         "segmentation": {"size": [HEIGHT, WIDTH], "counts": compressed["counts"].decode()}},
        {"id": 2, "image_id": 1, "category_id": 11, "iscrowd": 1,
         "segmentation": {"size": [HEIGHT, WIDTH], "counts": uncompressed_counts(a == 2)}},
        {"id": 3, "image_id": 2, "category_id": 10, "segmentation": [square]},
        {"id": 4, "image_id": 2, "category_id": 11, "segmentation": [triangle, [1, 40, 5, 40, 3, 46]]},
        {"id": 5, "image_id": 2, "category_id": 11, "iscrowd": 1,  # a second mask of one arm: united
         "segmentation": {"size": [HEIGHT, WIDTH], "counts": uncompressed_counts(b == 2)}},
        {"id": 6, "image_id": 3, "category_id": 10, "segmentation": [[1, 1, 1, 1, 1, 1]]},  # a mask of no pixel
        {"id": 7, "image_id": 4, "category_id": 10, "segmentation": [], "bbox": [1, 1, 4, 4]},  # a box: no mask
    ]
    got = decoded("coco", coco_doc(images, annotations))
    expected_12 = np.zeros((HEIGHT, WIDTH), np.uint8)
    expected_12[10:20, 10:20] = 1  # pycocotools fills [10, 20)
    polygons = coco_mask.frPyObjects([triangle, [1, 40, 5, 40, 3, 46]], HEIGHT, WIDTH)
    expected_12[coco_mask.decode(coco_mask.merge(polygons)).astype(bool) | (b == 2)] = 2
    assert_same(got, {0: a, 12: expected_12, 5: np.zeros((HEIGHT, WIDTH), np.uint8)})


def test_labelstudio_brushes_written_by_label_studios_encoder() -> None:
    """mask2rle (its fixed field sizes), and an editor-like RGBA image: the label's colour, alpha 255."""
    labels = label_map(12)
    rgba = np.zeros((HEIGHT, WIDTH, 4), np.uint8)
    rgba[labels == 1] = (255, 0, 0, 200)  # alpha at least half: painted
    rgba[0, 0] = (255, 0, 0, 100)  # alpha below half: not
    assert labels[0, 0] == 0
    task = {
        "id": 17,
        "data": {"image": "/data/upload/3/4f2a9c-frame_000012.jpg"},
        "annotations": [{"id": 5, "was_cancelled": False, "result": [
            brush_region("right", mask2rle((labels == 2).astype(np.uint8) * 255)),
            brush_region("left", encode_rle(rgba.ravel())),
            brush_region("left", encode_rle(np.zeros(WIDTH * HEIGHT * 4, np.uint8))),  # an empty one
            {"type": "rectanglelabels", "value": {"x": 1, "y": 1, "width": 5, "height": 5, "rectanglelabels": ["x"]}},
        ]}],
    }
    assert_same(decoded("labelstudio", json.dumps([task]).encode()), {12: labels})


def test_labelstudio_brush_literal_chunks_decode_as_label_studios_decoder() -> None:
    """@thi.ng/rle-pack also writes chunks of literal values (flag 0), which Label Studio's
    encoder never does: a stream with them, read by its decoder and by ours."""
    width, height = 5, 2
    values = [0, 255, 255, 7, 200, 0, 0, 129] * 5  # 40 values: 10 RGBA pixels
    bits = f"{len(values):032b}{7:05b}" + "".join(f"{s - 1:04b}" for s in (2, 3, 5, 8))
    for start in range(0, len(values), 8):
        chunk = values[start : start + 8]
        bits += "0" + "10" + f"{len(chunk) - 1:05b}" + "".join(f"{v:08b}" for v in chunk)
    bits += "0" * (-len(bits) % 8)
    rle = list(int(bits, 2).to_bytes(len(bits) // 8, "big"))
    reference = decode_rle(rle).reshape(height, width, 4)[..., 3] >= 128
    assert np.array_equal(labelstudio_brush_mask(rle, width, height), reference)
    assert reference.sum() == 5


def brush_region(label: str, rle: list[int], width: int = WIDTH, height: int = HEIGHT) -> dict[str, Any]:
    return {
        "id": f"r-{label}", "from_name": "tool", "to_name": "image", "type": "brushlabels",
        "original_width": width, "original_height": height, "image_rotation": 0,
        "value": {"format": "rle", "rle": rle, "brushlabels": [label]},
    }


def polygon_region(label: str, points: list[list[float]], kind: str = "polygonlabels") -> dict[str, Any]:
    return {
        "id": f"p-{label}", "type": kind, "original_width": WIDTH, "original_height": HEIGHT,
        "value": {"points": points, "closed": True, kind: [label]},
    }


def test_labelstudio_polygons_fill_the_pixels_they_cover() -> None:
    """Points in percent: x 25 % to 50 % of 64 px is pixels 16 to 31; y 25 % to 50 % of 48 px, 12 to 23."""
    task = {"data": {"frame": "4", "surgery": str(SURGERY)}, "annotations": [{"result": [
        polygon_region("left", [[25, 25], [50, 25], [50, 50], [25, 50]]),
        polygon_region("right", [[0, 0], [12.5, 0], [12.5, 12.5]]),  # 8 px by 6 px, half of it
    ]}]}
    expected = np.zeros((HEIGHT, WIDTH), np.uint8)
    expected[12:24, 16:32] = 1
    got = decoded("labelstudio", json.dumps(task).encode())[4]
    assert np.array_equal(got == 1, expected == 1)
    # The triangle (0, 0), (8, 0), (8, 6): pixels whose centre lies clearly inside are painted,
    # clearly outside are not (on its edges, either).
    yy, xx = np.mgrid[0:HEIGHT, 0:WIDTH] + 0.5
    inside = yy - xx * 6 / 8  # < 0 above the diagonal
    clearly_in = (inside < -0.4) & (xx < 7.6) & (yy > 0.4)
    clearly_out = (inside > 0.4) | (xx > 8.4)
    assert (got[clearly_in] == 2).all() and not (got[clearly_out] == 2).any()


def test_labelstudio_takes_each_tasks_latest_annotation_and_skips_the_unannotated() -> None:
    old, new = label_map(0), label_map(3)
    enc = encodings({0: old, 3: new})
    newest = {"id": 2, "updated_at": "2026-01-02T10:00:00Z", "result": service.labelstudio_result(enc, 3)}
    annotations = [
        {"id": 1, "updated_at": "2026-01-01T10:00:00Z", "result": service.labelstudio_result(enc, 0)},
        newest,
        {"id": 3, "updated_at": "2026-01-03T10:00:00Z", "was_cancelled": True, "result": []},
    ]
    tasks = [
        {"id": 1, "data": {"frame": 5, "surgery": str(SURGERY)}, "annotations": annotations},
        {"id": 2, "data": {"frame": 6, "surgery": str(SURGERY)}, "annotations": []},
        {"id": 3, "data": {"frame": 8}, "annotations": [{"id": 9, "was_cancelled": True, "result": []}]},
        {"id": 4, "data": {"image": f"https://ssts/v1/surgeries/{SURGERY}/frames/9.jpg?expires=1"},
         "annotations": [{"id": 10, "result": []}]},  # a frame without tool
    ]
    assert latest_annotation(annotations) is newest
    got = decoded("labelstudio", json.dumps(tasks).encode())
    assert_same(got, {5: new, 9: np.zeros((HEIGHT, WIDTH), np.uint8)})
    assert decode_corrections("labelstudio", json.dumps(tasks[1:3]).encode(), target()) == []


def test_labelstudio_one_task_a_webhook_payload_and_decode_labelstudio_task() -> None:
    labels = label_map(12)
    enc = encodings({12: labels})
    task = {"id": 8, "data": {"image": "/data/local-files/?d=frames/frame_000013.jpg"}}
    annotation = {"id": 4, "result": service.labelstudio_result(enc, 12)}
    frame = decode_labelstudio_task(task, annotation, target(frame_base=1))
    assert isinstance(frame, DecodedFrame) and frame.frame == 12 and frame.entry == "task 8"
    assert np.array_equal(frame.labels, labels)
    payload = {"action": "ANNOTATION_UPDATED", "task": task, "annotation": annotation}
    assert_same(decoded("labelstudio", json.dumps(payload).encode(), target(frame_base=1)), {12: labels})
    single = {**task, "annotations": [annotation]}
    assert_same(decoded("labelstudio", json.dumps(single).encode()), {13: labels})


def cvat_xml(images: str, meta: str = "") -> bytes:
    return f'<?xml version="1.0" encoding="utf-8"?><annotations><version>1.1</version><meta>{meta}</meta>{images}' \
        "</annotations>".encode()


def sdk_mask(label: str, mask: NDArray[np.bool_], z_order: int = 0) -> str:
    """A <mask> from CVAT's SDK encoder: its points are the RLE, then the box's corners (inclusive)."""
    *rle, left, top, right, bottom = (int(v) for v in encode_mask(mask))
    return (f'<mask label="{label}" source="manual" occluded="0" rle="{", ".join(map(str, rle))}" left="{left}" '
            f'top="{top}" width="{right - left + 1}" height="{bottom - top + 1}" z_order="{z_order}"></mask>')


def test_cvat_masks_written_by_cvats_sdk_and_shapes_painted_by_z_order() -> None:
    """And the images without a mask or polygon, which CVAT lists too, are frames nobody labelled."""
    labels = label_map(0)
    big = np.zeros((HEIGHT, WIDTH), bool)
    big[20:40, 30:60] = True  # right over the disc, then left over it (the higher z_order wins)
    image = (
        f'<image id="0" name="frame_000002" width="{WIDTH}" height="{HEIGHT}">'
        + sdk_mask("left", big, z_order=2)
        + sdk_mask("right", labels == 2)
        + sdk_mask("left", labels == 1)
        + '<box label="left" xtl="1" ytl="1" xbr="9" ybr="9" z_order="5"></box>'
        + '<polyline label="left" points="1,1;9,9" z_order="5"></polyline>'
        + '<tag label="left"></tag></image>'
        + '<image id="1" name="frame_000009" width="64" height="48"><box label="left" xtl="1" ytl="1" xbr="9" '
        'ybr="9"></box></image><image id="2" name="cat.jpg" width="640" height="480"></image>'
    )
    expected = labels.copy()
    expected[big] = 1
    assert_same(decoded("cvat", cvat_xml(image)), {2: expected})


def test_cvat_images_of_our_export_are_matched_by_id_when_their_name_has_no_frame() -> None:
    labels = label_map(3)
    image = f'<image id="6" name="renamed.png" width="{WIDTH}" height="{HEIGHT}">' + sdk_mask("left", labels == 1)
    meta = f'<ssts_frames numbering="0-based" surgery="{SURGERY}"><frame id="6" name="frame_000006"/></ssts_frames>'
    assert_same(decoded("cvat", cvat_xml(image + "</image>", meta)), {6: labels})
    refused(CorrectionsUnmatched, "cvat", cvat_xml(image + "</image>"), "name='renamed.png'", "no frame number")


def test_cvat_video_skips_shapes_outside_their_track() -> None:
    square = np.zeros((HEIGHT, WIDTH), bool)
    square[5:9, 5:9] = True
    *rle, left, top, right, bottom = (int(v) for v in encode_mask(square))
    box = f'rle="{", ".join(map(str, rle))}" left="{left}" top="{top}" width="{right - left + 1}" ' \
        f'height="{bottom - top + 1}"'
    tracks = (
        f'<track id="0" label="right"><mask frame="4" outside="0" {box}></mask>'
        f'<mask frame="5" outside="1" {box}></mask></track>'
        '<track id="1" label="left"><polygon frame="4" outside="0" points="20,20;30,20;30,30;20,30"></polygon>'
        '<polygon frame="6" outside="0" points="20,20;30,20;30,30;20,30"></polygon>'
        '<polygon frame="7" outside="1" points="20,20;30,20;30,30;20,30"></polygon></track>'
    )
    meta = f"<task><original_size><width>{WIDTH}</width><height>{HEIGHT}</height></original_size></task>"
    got = decoded("cvat", cvat_xml(tracks, meta))
    polygon = np.zeros((HEIGHT, WIDTH), np.uint8)
    polygon[20:30, 20:30] = 1
    assert_same(got, {4: np.where(square, 2, polygon).astype(np.uint8), 6: polygon})


def test_cvat_mask_zip_with_stray_folders_and_labels() -> None:
    """CVAT's zip lists every task label, used or not; names as its video tasks' frames."""
    labels = label_map(0)
    colors = {0: (0, 0, 0), 1: (250, 50, 50), 2: (36, 36, 240)}
    rgb = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    for value, color in colors.items():
        rgb[labels == value] = color
    labelmap = "# label:color_rgb:parts:actions\nbackground:0,0,0::\nleft:250,50,50::\nRight:36,36,240::\n" \
        "scissors:1,2,3::\n"
    body = zipped({
        "labelmap.txt": labelmap.encode(),
        "ImageSets/Segmentation/default.txt": b"frame_000011\nframe_000013\n",  # 13: no PNG, not labelled
        "SegmentationClass/frame_000011.png": encode_png(rgb),
        "SegmentationObject/frame_000011.png": encode_png(rgb[..., ::-1].copy()),
    })
    assert_same(decoded("cvat-mask", body), {11: labels})


@pytest.fixture(scope="module")
def datumaro_files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The label maps of FRAMES written by datumaro (datumaro_writer.py), once for the module."""
    if not DATUMARO_PYTHON.is_file():
        message = f"{DATUMARO_PYTHON.parent.parent} is missing: scripts/setup.sh --test installs datumaro there"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message + " (CI runs these tests)")
    folder = tmp_path_factory.mktemp("datumaro")
    arrays: dict[str, Any] = {f"labels_{i}": m for i, m in maps().items()}
    np.savez(folder / "in.npz", arms=np.array(json.dumps(ARMS)), polygon=np.array(TRIANGLE), **arrays)
    run = subprocess.run(
        [str(DATUMARO_PYTHON), str(WRITER), str(folder / "in.npz"), str(folder / "out")],
        capture_output=True, text=True, timeout=300, env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"},
    )
    if run.returncode != 0:
        print(run.stderr[-4000:], file=sys.stderr)
        pytest.fail(f"datumaro could not write the files: {run.stderr.strip().splitlines()[-1:]}")
    return folder / "out"


def zip_folder(folder: Path) -> bytes:
    return zipped({str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()})


@pytest.mark.slow
def test_cvat_for_images_written_by_datumaro(datumaro_files: Path) -> None:
    expected = maps()  # and the writer's polygon drawn over the first frame's masks
    rle = coco_mask.frPyObjects([TRIANGLE], HEIGHT, WIDTH)
    expected[min(FRAMES)][coco_mask.decode(coco_mask.merge(rle)).astype(bool)] = 2
    body = (datumaro_files / "cvat" / "default.xml").read_bytes()
    assert b"<polygon" in body and b"<mask" in body
    del expected[7]  # listed without shapes: nobody labelled it
    assert_same(decoded("cvat", body), expected)


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["voc", "voc_palette"])
def test_segmentation_mask_written_by_datumaro(datumaro_files: Path, layout: str) -> None:
    body = zip_folder(datumaro_files / layout)
    labelmap = (datumaro_files / layout / "labelmap.txt").read_text()
    assert ("200,10,10" in labelmap) == (layout == "voc")  # with colours, and without
    expected = maps()
    del expected[7]  # listed in ImageSets without a PNG: no mask, nobody labelled it
    assert_same(decoded("cvat-mask", body), expected)


# Refusals: each problem, its status, and the entry it names.


def test_an_unknown_format_is_refused_with_the_formats() -> None:
    error = refused(CorrectionsFormatUnknown, "yolo", b"", "'yolo'", ", ".join(FORMATS))
    assert error.status == 400 and error.extensions["formats"] == list(FORMATS)


@pytest.mark.parametrize(("fmt", "body", "fragment"), [
    ("coco", b"\xff not json", "not JSON"),
    ("coco", b"[]", "not a COCO document"),
    ("labelstudio", b'{"nothing": 1}', "not Label Studio's JSON export"),
    ("labelstudio", b"[" * 100_000, "nested too deep"),
    ("cvat", b"<annotations><image></annotations>", "not XML"),
    ("cvat", b"<svg></svg>", "not <annotations>"),
    ("cvat", zipped({"x.txt": b""}), "no annotations.xml"),
    ("cvat-mask", b"<xml/>", "not a zip"),
    ("cvat-mask", zipped({"SegmentationClass/frame_000001.png": b""}), "no labelmap.txt"),
    ("png-zip", b"PK\x03\x04 broken", "zip archive is broken"),
])
def test_files_that_are_not_their_format_are_unreadable(fmt: str, body: bytes, fragment: str) -> None:
    refused(CorrectionsUnreadable, fmt, body, fragment)


def test_xml_with_a_doctype_is_refused_before_any_entity_expands() -> None:
    bomb = b'<?xml version="1.0"?><!DOCTYPE a [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;">]>' \
        b"<annotations>&b;</annotations>"
    refused(CorrectionsUnreadable, "cvat", bomb, "DOCTYPE")


def good_coco_annotation(image_id: int, k: int) -> dict[str, Any]:
    rle = coco_mask.encode(np.asfortranarray(label_map(0) == 1, dtype=np.uint8))
    return {"id": k, "image_id": image_id, "category_id": 10,
            "segmentation": {"size": [HEIGHT, WIDTH], "counts": rle["counts"].decode()}}


def coco_images(*names: str, width: int = WIDTH) -> list[dict[str, Any]]:
    return [{"id": k + 1, "file_name": name, "width": width, "height": HEIGHT} for k, name in enumerate(names)]


@pytest.mark.parametrize(("segmentation", "fragment"), [
    ({"size": [HEIGHT, WIDTH], "counts": [5, 6]}, "adding up to 48x64"),
    ({"size": [HEIGHT, WIDTH], "counts": [-1, HEIGHT * WIDTH + 1]}, "adding up to"),
    ({"size": [HEIGHT, WIDTH], "counts": "00`"}, "cut short or corrupt"),
    ({"size": [HEIGHT, WIDTH], "counts": "PP" * 3000}, "cut short or corrupt"),
    ({"size": [HEIGHT, WIDTH], "counts": "0 1"}, "compressed RLE counts hold ' '"),
    ({"size": [HEIGHT, WIDTH], "counts": coco_mask.encode(np.ones((10, 10), np.uint8, order="F"))["counts"].decode()},
     "adding up to"),
    ([[1, 2, 3, 4]], "at least 3 points"),
    ([[1, 2, 3, 4, 1e9, 5]], "far outside"),
    ({"counts": "00"}, "size [height, width]"),
])
def test_malformed_coco_segmentations_are_unreadable_and_name_the_annotation(
    segmentation: Any, fragment: str
) -> None:
    annotations = [good_coco_annotation(1, 1), {"id": 2, "image_id": 2, "category_id": 11,
                                                "segmentation": segmentation}]
    body = coco_doc(coco_images("frame_000001.jpg", "frame_000002.jpg"), annotations)
    error = refused(CorrectionsUnreadable, "coco", body, "annotations[1] (image 2)", fragment)
    assert error.extensions["entry"] == "annotations[1] (image 2)"


def test_malformed_labelstudio_brushes_are_unreadable() -> None:
    rle = mask2rle((label_map(0) == 1).astype(np.uint8) * 255)
    cases = [
        (rle[: len(rle) // 2], "cut short"),
        (mask2rle(np.zeros((HEIGHT, WIDTH + 1), np.uint8)), f"not the {WIDTH * HEIGHT * 4} of a {WIDTH}x{HEIGHT}"),
        ([*rle[:-3], 999], "a list of numbers 0-255"),
    ]
    for bad, fragment in cases:
        task = {"id": 41, "data": {"frame": 1}, "annotations": [{"result": [brush_region("left", bad)]}]}
        error = refused(CorrectionsUnreadable, "labelstudio", json.dumps([task]).encode(), "task 41 result[0]",
                        fragment)
        assert error.extensions["entry"] == "task 41 result[0]"


def test_a_malformed_cvat_mask_is_unreadable() -> None:
    image = f'<image id="0" name="frame_000001" width="{WIDTH}" height="{HEIGHT}">' \
        '<mask label="left" rle="3, 4, 5" left="2" top="2" width="4" height="4"></mask></image>'
    refused(CorrectionsUnreadable, "cvat", cvat_xml(image), "name='frame_000001'", "adding up to 4x4 = 16")
    image = f'<image id="0" name="frame_000001" width="{WIDTH}" height="{HEIGHT}">' \
        f'<mask label="left" rle="0, 16" left="{WIDTH - 2}" top="2" width="4" height="4"></mask></image>'
    refused(CorrectionsWrongSize, "cvat", cvat_xml(image), "does not lie inside the 64x48 frames")


def test_unmatched_entries_are_listed_with_how_frames_are_matched() -> None:
    images = coco_images("frame_000001.jpg", "cat.jpg", "frame_000999.jpg", "frame_000002.jpg")
    annotations = [good_coco_annotation(k, k) for k in (1, 2, 3, 4)]
    error = refused(
        CorrectionsUnmatched, "coco", coco_doc(images, annotations),
        "2 entries", "images[1] ('cat.jpg')", "images[2] ('frame_000999.jpg') (frame 999, outside the video's "
        "frames 0-19)", "file_name (frame_NNNNNN", "Nothing was stored",
    )
    assert error.extensions["unmatched"] == 2 and len(error.extensions["entries"]) == 2


def test_many_unmatched_entries_are_counted_past_the_first_twenty() -> None:
    body = zipped({f"mask_{k}.png": encode_png(label_map(7)) for k in range(25)})
    error = refused(CorrectionsUnmatched, "png-zip", body, "25 entries", "'mask_0.png'", "and 5 more", "NNNNN.png")
    assert len(error.extensions["entries"]) == 20


def test_labelstudio_tasks_of_another_surgery_are_unmatched() -> None:
    other = uuid.uuid4()
    result = [polygon_region("left", [[0, 0], [10, 0], [10, 10]])]
    tasks = [
        {"id": 1, "data": {"frame": 2, "surgery": str(SURGERY)}, "annotations": [{"result": result}]},
        {"id": 2, "data": {"frame": 3, "surgery": str(other)}, "annotations": [{"result": result}]},
        {"id": 3, "data": {"image": f"http://h/v1/surgeries/{other}/frames/4.jpg"}, "annotations": [{"result": []}]},
        {"id": 4, "data": {"image": "http://h/photo.jpg"}, "annotations": [{"result": []}]},
    ]
    refused(CorrectionsUnmatched, "labelstudio", json.dumps(tasks).encode(), "3 entries",
            f"task 2 (a frame of surgery {other})", f"task 3 (a frame of surgery {other})", "task 4 (no data.frame")


def test_cvat_of_another_surgery_is_unmatched() -> None:
    other = uuid.uuid4()
    body = cvat_xml(f'<image id="0" name="frame_000001" width="{WIDTH}" height="{HEIGHT}"></image>',
                    f'<ssts_frames numbering="0-based" surgery="{other}"></ssts_frames>')
    refused(CorrectionsUnmatched, "cvat", body, f"a frame of surgery '{other}'")


def test_unknown_labels_name_the_arms_and_the_mapping() -> None:
    images = coco_images("frame_000001.jpg", "frame_000002.jpg")
    annotations = [good_coco_annotation(1, 1), {**good_coco_annotation(2, 2), "category_id": 12}]
    body = coco_doc(images, annotations, ("left", "right", "Scissors"))
    error = refused(CorrectionsUnknownLabels, "coco", body, "'Scissors'", "annotations[1] (image 2)",
                    "its arms are left, right", "labels=LABEL:ARM")
    assert error.extensions["labels"] == ["Scissors"] and error.extensions["arms"] == list(ARMS)
    assert sorted(decoded("coco", body, target(labels={"Scissors": "right"}))) == [1, 2]
    refused(CorrectionsUnknownLabels, "coco", body, "'Scissors'", where=target(labels={"Scissors": "psm3"}))
    # "tool" is the arm of a one-arm surgery only
    refused(CorrectionsUnknownLabels, "coco", coco_doc(images[:1], annotations[:1], ("tool",)), "'tool'")


def test_unknown_colours_and_values_are_refused() -> None:
    rgb = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    rgb[3, 3] = (9, 9, 9)
    body = zipped({"labelmap.txt": b"background:0,0,0::\nleft:128,0,0::\n",
                   "SegmentationClass/frame_000001.png": encode_png(rgb)})
    refused(CorrectionsUnreadable, "cvat-mask", body, "'SegmentationClass/frame_000001.png'",
            "colours 9,9,9 are not in labelmap.txt")
    body = zipped({"0001.png": encode_png(label_map(0)), "0002.png": encode_png(label_map(0) * 3)})
    refused(CorrectionsUnknownLabels, "png-zip", body, "'value 3'", "'0002.png'")


@pytest.mark.parametrize(("fmt", "make", "fragment"), [
    ("coco", lambda: coco_doc(coco_images("frame_000001.jpg", width=32), [good_coco_annotation(1, 1)]),
     "images[0] ('frame_000001.jpg') is 32x48"),
    ("labelstudio", lambda: json.dumps([{"id": 3, "data": {"frame": 1}, "annotations": [{"result": [
        brush_region("left", mask2rle(np.zeros((HEIGHT * 2, WIDTH * 2), np.uint8)), WIDTH * 2, HEIGHT * 2),
    ]}]}]).encode(), "task 3 result[0] is 128x96"),
    ("cvat", lambda: cvat_xml('<image id="0" name="frame_000001" width="640" height="480">'
                              '<polygon label="left" points="1,1;9,1;9,9"></polygon></image>'), "is 640x480"),
    ("png-zip", lambda: zipped({"00001.png": encode_png(np.zeros((HEIGHT, WIDTH + 1), np.uint8))}), "is 65x48"),
    ("cvat-mask", lambda: zipped({"labelmap.txt": b"background:0,0,0::\n",
                                  "SegmentationClass/frame_000001.png": encode_png(np.zeros((9, 9, 3), np.uint8))}),
     "is 9x9"),
])
def test_entries_of_another_size_are_refused(fmt: str, make: Callable[[], bytes], fragment: str) -> None:
    error = refused(CorrectionsWrongSize, fmt, make(), fragment, "64x48")
    assert error.extensions["frame_size"] == [WIDTH, HEIGHT]


def test_a_png_is_refused_by_its_header_before_it_is_decoded() -> None:
    png = bytearray(encode_png(np.zeros((HEIGHT, WIDTH), np.uint8)))
    png[16:24] = (50_000).to_bytes(4, "big") * 2  # a 50000 x 50000 header on a tiny PNG
    refused(CorrectionsWrongSize, "png-zip", zipped({"00001.png": bytes(png)}), "is 50000x50000")


def test_a_zip_member_past_the_limit_is_not_inflated(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(formats, "MAX_MEMBER_BYTES", 1000)
    body = zipped({"00001.png": encode_png(np.zeros((HEIGHT, WIDTH), np.uint8)) + b"\0" * 2000})
    refused(CorrectionsUnreadable, "png-zip", body, "'00001.png'", "more than this server's limit of 1000")


def test_a_frame_given_twice_is_refused_with_both_entries() -> None:
    body = zipped({"3.png": encode_png(label_map(3)), "x/frame_000003.png": encode_png(label_map(3))})
    error = refused(CorrectionsDuplicateFrames, "png-zip", body, "frame 3: '3.png' and 'x/frame_000003.png'")
    assert error.extensions["frames"]


def test_one_bad_entry_among_good_ones_refuses_the_whole_file() -> None:
    enc = encodings(maps())
    doc = json.loads(service._coco(enc, _frames(enc), SURGERY))
    assert decoded("coco", json.dumps(doc).encode())
    doc["annotations"][-1]["segmentation"]["counts"] = "garbage?"
    with pytest.raises(CorrectionsUnreadable):
        decode_corrections("coco", json.dumps(doc).encode(), target())

"""Labellers' corrections as the labelling tools export them, decoded to per-frame label maps.

The inverse of the exports (server/exports): a file that a labeller corrected in Label Studio
or CVAT, or our own export itself, becomes per frame an (H, W) uint8 label map, 0 background
and i + 1 where arm i is. Pure: bytes in, arrays out, nothing stored.

- `coco`: COCO instances with masks; RLE (compressed or not) or polygons.
- `labelstudio`: Label Studio's JSON export (a list of tasks), one task, or a webhook's
  `{"task", "annotation"}`; brush RLE and polygon regions.
- `cvat`: CVAT for images 1.1 or CVAT for video 1.1 XML, bare or in CVAT's zip; masks and polygons.
- `cvat-mask`: CVAT's Segmentation mask 1.1 zip (`labelmap.txt`, `SegmentationClass/*.png`).
- `png-zip`: a zip of single-channel label map PNGs named by frame.

Which frames a file corrects: each PNG (all background: a frame without tool), each Label
Studio task's latest annotation (an empty result: a frame without tool; a task not annotated
yet is skipped), and each COCO image, CVAT image or frame that holds a mask or polygon. The
tools list every frame of a task in their COCO and CVAT exports, annotated or not, so there
an image without a mask is one nobody labelled, and is skipped, unless the file is our own
export (COCO's `info.frame_numbering`, CVAT's `<ssts_frames>`), whose every image is a frame.

A file is taken whole or not at all: every entry that matches no frame, every label that names
no arm, is collected and refused in one problem; a malformed entry or one of another size
refuses the file at once. Where regions of two arms overlap, the later one in the file wins
(in CVAT, the higher `z_order`). Nothing is unbounded: RLEs must add up to their frame before
anything is allocated, a PNG's size is read from its header before it is decoded, and a zip
member's declared size is checked before it is inflated.
"""

from __future__ import annotations

import datetime as dt
import io
import json
import math
import re
import uuid
import xml.etree.ElementTree as ET
import zipfile
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import PurePosixPath
from typing import Any
from xml.parsers import expat

import cv2
import numpy as np
from numpy.typing import NDArray
from pycocotools import mask as coco_mask

from ..exports.labels import BACKGROUND, voc_color
from ..labelstudio.matching import frame_number
from .errors import (
    CorrectionsDuplicateFrames,
    CorrectionsFormatUnknown,
    CorrectionsUnknownLabels,
    CorrectionsUnmatched,
    CorrectionsUnreadable,
    CorrectionsWrongSize,
)

FORMATS = ("coco", "labelstudio", "cvat", "cvat-mask", "png-zip")
TOOL_LABEL = "tool"  # the one label of a binary segmentation's exports: the arm of a one-arm surgery

_MiB = 1024 * 1024
MAX_ZIP_MEMBERS = 200_000
MAX_MEMBER_BYTES = 64 * _MiB  # one PNG (or list) of a zip, inflated: a frame's label map takes far less
MAX_XML_BYTES = 256 * _MiB  # CVAT's annotations.xml in its zip, inflated
SHOWN_ENTRIES = 20
_SHOWN_CHARS = 120
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# Label Studio's brush: values of 8 bits (R, G, B, alpha per pixel); a pixel is painted where
# its alpha is at least half (the editor draws 255, anti-aliased edges less).
_LS_WORD_BITS = 8
_LS_HEADER_BITS = 32 + 5 + 4 * 4
_LS_ALPHA_PAINTED = 128
# Polygon points further out than one frame's size beyond its edges are a mistake, and would
# cost the rasteriser their length.
_POLYGON_MARGIN = 1.0
# A name's frame: `frame_000123` (CVAT's names of a video task's frames, ours), after any
# prefix such as Label Studio's upload hash (`4f2a-frame_000123`), or a bare number (`00123`).
_FRAME_STEM = re.compile(r"(?:^|.*[^0-9A-Za-z])frame_([0-9]{1,9})$|^([0-9]{1,9})$", re.IGNORECASE)
_OUR_SURGERY_URL = re.compile(r"/v1/surgeries/([0-9a-fA-F-]{32,36})/frames/[0-9]{1,9}\.jpg")

LabelMap = NDArray[np.uint8]
Mask = NDArray[np.bool_]

HOW_MATCHED = {
    "coco": "an image's frame_index, else its file_name (frame_NNNNNN, or a bare number, with any extension), "
    "else, in a file of our coco export, its id",
    "labelstudio": "a task's data.frame (0-based; data.surgery, when given, must be this surgery's id), else the "
    "frame number in its image URL or file name (.../frames/123.jpg, frame_000123.jpg, 00123.png)",
    "cvat": "an <image>'s name (frame_NNNNNN, or a bare number, any extension or folder), else, in a file of our "
    "cvat export, its id; a track's shapes by their frame",
    "cvat-mask": "the name of SegmentationClass/frame_NNNNNN.png (or NNNNNN.png)",
    "png-zip": "the PNG's name: NNNNN.png or frame_NNNNNN.png (the 0-based index, any zero padding, in any folder)",
}


@dataclass(frozen=True)
class CorrectionTarget:
    """What corrections must fit: the surgery's video (its frame count and size) and its arms.

    Attributes:
        arms: the arms' names in order; value i + 1 in a label map is arms[i].
        labels: the labelling tool's label names -> arm names, for a team's own project whose
            labels are not named as the arms.
        frame_base: 1 when a team's image file names count frames from 1 (Label Studio's image
            URLs and file names only, as a connection's `frame_base`).
    """

    surgery_id: uuid.UUID
    frame_count: int
    width: int
    height: int
    arms: tuple[str, ...]
    labels: Mapping[str, str] = field(default_factory=dict)
    frame_base: int = 0


@dataclass(frozen=True)
class DecodedFrame:
    """One corrected frame: its 0-based index, its (height, width) label map (0 background,
    i + 1 arm i), and the entry of the file it came from, for messages."""

    frame: int
    labels: LabelMap
    entry: str


def decode_corrections(fmt: str, body: bytes, target: CorrectionTarget) -> list[DecodedFrame]:
    """The frames a labelling tool's file corrects, in ascending order; [] when it holds none
    (a Label Studio export whose tasks have no annotation yet).

    Raises:
        CorrectionsFormatUnknown: `fmt` is not one of FORMATS.
        CorrectionsUnreadable: the file, or an entry of it, is not what the format says.
        CorrectionsUnmatched: entries that match no frame of the surgery's video.
        CorrectionsUnknownLabels: labels that name no arm.
        CorrectionsWrongSize: an image or mask of another size than the video's frames.
        CorrectionsDuplicateFrames: a frame given twice.
    """
    decode = _DECODERS.get(fmt)
    if decode is None:
        raise CorrectionsFormatUnknown(
            f"unknown corrections format {_shown(fmt)}; expected one of {', '.join(FORMATS)}",
            field="format", formats=list(FORMATS),
        )
    frames = _Frames(fmt, target)
    decode(body, frames)
    return frames.result()


def decode_labelstudio_task(
    task: Mapping[str, Any], annotation: Mapping[str, Any], target: CorrectionTarget
) -> DecodedFrame:
    """One Label Studio task's frame as `annotation` (one of its annotations, as a webhook
    sends them) draws it. The problems of `decode_corrections`."""
    frames = _Frames("labelstudio", target)
    _labelstudio_task(task, annotation, _task_entry(task, 0), frames)
    return frames.result()[0]


def latest_annotation(annotations: Any) -> Mapping[str, Any] | None:
    """A Label Studio task's annotation that counts: the newest (by `updated_at`, then
    `created_at`, then `id`) of those not cancelled (skipped); None when there is none."""
    if not isinstance(annotations, list):
        return None
    usable = [a for a in annotations if isinstance(a, dict) and not a.get("was_cancelled")]
    if not usable:
        return None
    return max(usable, key=_annotation_age)


# The file's entries, gathered: their frames, and what is wrong with them.


class _Frames:
    """The frames of one file, and its unmatched entries and unknown labels, which are all
    reported together once the file has been read (`result`)."""

    def __init__(self, fmt: str, target: CorrectionTarget) -> None:
        self.fmt = fmt
        self.target = target
        self._decoded: dict[int, DecodedFrame] = {}
        self._unmatched: list[str] = []
        self._unknown: dict[str, list[str]] = {}
        self._duplicates: list[str] = []
        self._arm_values = {name.casefold(): i + 1 for i, name in enumerate(target.arms)}
        self._mapped = {label.casefold(): arm for label, arm in target.labels.items()}

    def claim(self, entry: str, frame: int | None, why: str = "") -> LabelMap | None:
        """A blank label map for the frame the entry shows, or None when it matches none
        (recorded): no frame (`why` says why), outside the video, or given before."""
        count = self.target.frame_count
        if frame is None:
            self._unmatched.append(f"{entry} ({why or 'no frame number in its name'})")
        elif not 0 <= frame < count:
            self._unmatched.append(f"{entry} (frame {frame}, outside the video's frames 0-{count - 1})")
        elif frame in self._decoded:
            self._duplicates.append(f"frame {frame}: {self._decoded[frame].entry} and {entry}")
        else:
            labels = np.zeros((self.target.height, self.target.width), dtype=np.uint8)
            self._decoded[frame] = DecodedFrame(frame, labels, entry)
            return labels
        return None

    def unmatched(self, entry: str, why: str) -> None:
        self._unmatched.append(f"{entry} ({why})")

    def unknown(self, label: str, entry: str) -> None:
        entries = self._unknown.setdefault(label, [])
        if len(entries) < 3:  # enough to find the label in the file
            entries.append(entry)

    def value(self, label: str, entry: str) -> int | None:
        """The label map value of a tool's label: through `target.labels`, then the arm of that
        name (any case), then `tool` for a one-arm surgery; None (recorded) when none fits."""
        arm = self.target.labels.get(label, self._mapped.get(label.casefold(), label))
        value = self._arm_values.get(arm.casefold())
        if value is None and arm.casefold() == TOOL_LABEL and len(self.target.arms) == 1:
            value = 1
        if value is None:
            self.unknown(label, entry)
        return value

    def check_size(self, entry: str, width: int, height: int) -> None:
        target = self.target
        if (width, height) != (target.width, target.height):
            raise CorrectionsWrongSize(
                f"{entry} is {width}x{height}, but the frames of surgery {target.surgery_id}'s video are "
                f"{target.width}x{target.height}: correct masks on the video's own frames (its frames.zip or "
                "frame images), not resized ones",
                entry=entry, size=[width, height], frame_size=[target.width, target.height],
            )

    def result(self) -> list[DecodedFrame]:
        target = self.target
        if self._unmatched:
            shown = self._unmatched[:SHOWN_ENTRIES]
            more = len(self._unmatched) - len(shown)
            count = len(self._unmatched)
            entries = "1 entry of the {} file matches" if count == 1 else f"{count} entries of the {{}} file match"
            raise CorrectionsUnmatched(
                f"{entries.format(self.fmt)} no frame of surgery "
                f"{target.surgery_id}: {'; '.join(shown)}" + (f"; and {more} more" if more else "")
                + f". Frames are matched by {HOW_MATCHED[self.fmt]}; the video has frames 0-{target.frame_count - 1}. "
                "Nothing was stored: remove those entries, or send them to their own surgery",
                entries=shown, unmatched=len(self._unmatched),
            )
        if self._unknown:
            names = sorted(self._unknown)[:SHOWN_ENTRIES]
            where = "; ".join(f"{_shown(n)} in {', '.join(self._unknown[n])}" for n in names)
            others = f" and {len(self._unknown) - len(names)} more" if len(self._unknown) > len(names) else ""
            arms = list(target.arms)
            one_arm = " (or tool: the surgery has one arm)" if len(arms) == 1 else ""
            raise CorrectionsUnknownLabels(
                f"labels {', '.join(_shown(n) for n in names)}{others} name no arm of surgery {target.surgery_id} "
                f"({where}); its arms are {', '.join(arms)}{one_arm}. Name the labels as the arms (case does not "
                "matter), or map each of the tool's labels to an arm with labels=LABEL:ARM,... Nothing was stored",
                labels=names, arms=arms,
            )
        if self._duplicates:
            raise CorrectionsDuplicateFrames(
                f"the {self.fmt} file gives frames more than once ({len(self._duplicates)}): "
                + "; ".join(self._duplicates[:SHOWN_ENTRIES])
                + ". Send each frame once (merge its masks into one entry). Nothing was stored",
                frames=self._duplicates[:SHOWN_ENTRIES],
            )
        return [self._decoded[i] for i in sorted(self._decoded)]


def _unreadable(fmt: str, what: str, entry: str | None = None) -> CorrectionsUnreadable:
    where = f"{entry}: " if entry else ""
    return CorrectionsUnreadable(
        f"the {fmt} file cannot be read: {where}{what}. Send the file as the tool exported it; nothing was stored",
        **({"entry": entry} if entry else {}),
    )


# COCO


def _decode_coco(body: bytes, frames: _Frames) -> None:
    doc = _json(body, "coco")
    if not isinstance(doc, dict) or not isinstance(doc.get("images"), list):
        raise _unreadable("coco", "it is not a COCO document (an object with an images[] list)")
    annotations, categories = doc.get("annotations", []), doc.get("categories", [])
    if not isinstance(annotations, list) or not isinstance(categories, list):
        raise _unreadable("coco", "annotations and categories must be lists")
    info = doc.get("info")
    ours = isinstance(info, dict) and "frame_numbering" in info
    names: dict[Any, str] = {}
    for k, category in enumerate(categories):
        if not (isinstance(category, dict) and _is_id(category.get("id")) and isinstance(category.get("name"), str)):
            raise _unreadable("coco", "a category needs an id and a name", f"categories[{k}]")
        names[category["id"]] = category["name"]
    masked = {
        a.get("image_id") for a in annotations
        if isinstance(a, dict) and (isinstance(a.get("segmentation"), dict) or a.get("segmentation"))
    }
    images: dict[Any, tuple[str, LabelMap | None]] = {}
    for k, image in enumerate(doc["images"]):
        if not isinstance(image, dict) or not _is_id(image.get("id")):
            raise _unreadable("coco", "an image needs an id", f"images[{k}]")
        file_name = image.get("file_name")
        entry = f"images[{k}]" + (f" ({_shown(file_name)})" if isinstance(file_name, str) else "")
        if image["id"] in images:
            raise _unreadable("coco", f"image id {image['id']} is given twice", entry)
        if not ours and image["id"] not in masked:  # listed, but nobody labelled it
            images[image["id"]] = (entry, None)
            continue
        frame = _int(image.get("frame_index"))
        if frame is None and isinstance(file_name, str):
            frame = _frame_of_name(file_name)
        if frame is None and ours:
            frame = _int(image["id"])
        labels = frames.claim(entry, frame)
        if labels is not None and "width" in image and "height" in image:
            width, height = _int(image["width"]), _int(image["height"])
            if width is None or height is None:
                raise _unreadable("coco", "width and height must be whole numbers", entry)
            frames.check_size(entry, width, height)
        images[image["id"]] = (entry, labels)
    for k, annotation in enumerate(annotations):
        if not isinstance(annotation, dict):
            raise _unreadable("coco", "an annotation must be an object", f"annotations[{k}]")
        entry = f"annotations[{k}] (image {_shown(annotation.get('image_id'))})"
        image_id = annotation.get("image_id")
        if not _is_id(image_id) or image_id not in images:
            raise _unreadable("coco", "its image_id is not in images[]", entry)
        _, labels = images[image_id]
        if labels is None:  # its image is skipped, or matched no frame (reported there)
            continue
        category = annotation.get("category_id")
        if not _is_id(category) or category not in names:
            raise _unreadable("coco", f"category_id {_shown(category)} is not in categories[]", entry)
        value = frames.value(names[category], entry)
        mask = _coco_segmentation(annotation.get("segmentation"), frames, entry)
        if value is not None:
            labels[mask] = value


def _coco_segmentation(segmentation: Any, frames: _Frames, entry: str) -> Mask:
    """An annotation's `segmentation`: RLE (compressed counts or a list) or polygons."""
    width, height = frames.target.width, frames.target.height
    if isinstance(segmentation, dict):
        size = segmentation.get("size")
        rows, cols = (_int(size[0]), _int(size[1])) if isinstance(size, list) and len(size) == 2 else (None, None)
        if rows is None or cols is None:
            raise _unreadable("coco", "an RLE needs its size [height, width]", entry)
        frames.check_size(entry, cols, rows)
        counts = segmentation.get("counts")
        if isinstance(counts, str):
            runs = _coco_string_counts(counts, entry)
        elif isinstance(counts, list):
            runs = [-1 if (c := _int(v)) is None else c for v in counts]
        else:
            raise _unreadable("coco", "an RLE's counts must be a string or a list of numbers", entry)
        return _runs_mask(runs, height, width, column_major=True, fmt="coco", entry=entry)
    if isinstance(segmentation, list):
        polygons = [_coco_polygon(p, frames, entry) for p in segmentation]
        return _polygons_mask(polygons, width, height)
    raise _unreadable("coco", "segmentation must be an RLE object or a list of polygons", entry)


def _coco_polygon(points: Any, frames: _Frames, entry: str) -> list[float]:
    if not isinstance(points, list) or len(points) < 6 or len(points) % 2:
        raise _unreadable("coco", "a polygon is a list of x, y coordinates, at least 3 points", entry)
    xy = [_number(v) for v in points]
    if any(v is None for v in xy):
        raise _unreadable("coco", "a polygon's coordinates must be finite numbers", entry)
    flat = [float(v) for v in xy if v is not None]
    _check_points(flat[0::2], flat[1::2], frames, "coco", entry)
    return flat


def _polygons_mask(polygons: list[list[float]], width: int, height: int) -> Mask:
    """Polygons (x, y, x, y, ... in pixels, pixel i spanning [i, i + 1)) filled as COCO, CVAT
    (through datumaro) and Label Studio's COCO export fill them: pycocotools' rasteriser."""
    if not polygons:
        return np.zeros((height, width), dtype=bool)
    rle = coco_mask.merge(coco_mask.frPyObjects(polygons, height, width))
    return np.asarray(coco_mask.decode(rle), dtype=bool)


def _coco_string_counts(text: str, entry: str) -> list[int]:
    """pycocotools' compressed counts (`rleFrString`): each count in 5-bit groups as characters
    from '0', the sign in the last group's 0x10, and from the fourth on, the difference from the
    count two before. Read here, not by pycocotools, which trusts the counts to fit the size."""
    counts: list[int] = []
    p, n = 0, len(text)
    while p < n:
        x = k = 0
        more = True
        while more:
            if p >= n or k >= 7:  # 35 bits are past any mask's count
                raise _unreadable("coco", "its compressed RLE counts are cut short or corrupt", entry)
            c = ord(text[p]) - 48
            if not 0 <= c < 64:
                raise _unreadable("coco", f"its compressed RLE counts hold {_shown(text[p])}", entry)
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            p += 1
            k += 1
            if not more and c & 0x10:
                x |= -1 << (5 * k)
        if len(counts) > 2:
            x += counts[-2]
        counts.append(x)
    return counts


# Label Studio


def _decode_labelstudio(body: bytes, frames: _Frames) -> None:
    doc = _json(body, "labelstudio")
    if isinstance(doc, dict) and isinstance(doc.get("task"), dict) and isinstance(doc.get("annotation"), dict):
        task = doc["task"]  # a webhook's payload
        _labelstudio_task(task, doc["annotation"], _task_entry(task, 0), frames)
        return
    tasks = [doc] if isinstance(doc, dict) and "data" in doc else doc
    if not isinstance(tasks, list):
        raise _unreadable("labelstudio", "it is not Label Studio's JSON export (a list of tasks) nor one task")
    for k, task in enumerate(tasks):
        if not isinstance(task, dict) or not isinstance(task.get("data"), dict):
            raise _unreadable("labelstudio", "a task is an object with its data", f"tasks[{k}]")
        annotation = latest_annotation(task.get("annotations"))
        if annotation is not None:
            _labelstudio_task(task, annotation, _task_entry(task, k), frames)


def _task_entry(task: Mapping[str, Any], k: int) -> str:
    task_id = task.get("id")
    return f"task {task_id}" if _is_id(task_id) else f"tasks[{k}]"


def _labelstudio_task(task: Mapping[str, Any], annotation: Mapping[str, Any], entry: str, frames: _Frames) -> None:
    data = task.get("data")
    if not isinstance(data, dict):
        raise _unreadable("labelstudio", "a task is an object with its data", entry)
    result = annotation.get("result")
    if not isinstance(result, list):
        raise _unreadable("labelstudio", "its annotation has no result list", entry)
    frame, why = _task_frame(data, frames.target)
    labels = frames.claim(entry, frame, why)
    if labels is None:
        return
    for j, region in enumerate(result):
        where = f"{entry} result[{j}]"
        if not isinstance(region, dict) or not isinstance(region.get("value"), dict):
            raise _unreadable("labelstudio", "a region is an object with a value", where)
        kind = region.get("type")
        if kind in ("brushlabels", "brush"):
            mask = _labelstudio_brush(region, frames, where)
        elif kind in ("polygonlabels", "polygon"):
            mask = _labelstudio_polygon(region, frames, where)
        else:  # rectangles, keypoints, choices: no mask
            continue
        value = frames.value(_region_label(region, frames, where), where)
        if value is not None:
            labels[mask] = value


def _task_frame(data: Mapping[str, Any], target: CorrectionTarget) -> tuple[int | None, str]:
    """The frame a task's data names, or None and why."""
    surgery = data.get("surgery")
    if surgery is not None:
        try:
            named = uuid.UUID(str(surgery))
        except ValueError:
            return None, f"data.surgery {_shown(surgery)} is not a surgery id"
        if named != target.surgery_id:
            return None, f"a frame of surgery {named}"
    frame = _int(data.get("frame"))
    if frame is not None:
        return frame, ""
    images = [data["image"]] if isinstance(data.get("image"), str) else []
    images += [v for k, v in data.items() if k != "image" and isinstance(v, str)]
    for image in images:
        ours = _OUR_SURGERY_URL.search(image)
        in_url = _uuid(ours.group(1)) if ours is not None else None
        if in_url is not None and in_url != target.surgery_id:
            return None, f"a frame of surgery {in_url}"
        found = frame_number(image, target.frame_base)
        if found is not None:
            return found, ""
    return None, "no data.frame, and no frame number in its image's URL or file name"


def _region_label(region: Mapping[str, Any], frames: _Frames, where: str) -> str:
    value = region["value"]
    names = next((value[k] for k in ("brushlabels", "polygonlabels", "labels") if k in value), None)
    if names is None and len(frames.target.arms) == 1:
        return TOOL_LABEL  # an unlabelled brush of a one-arm surgery
    if not (isinstance(names, list) and len(names) == 1 and isinstance(names[0], str)):
        raise _unreadable("labelstudio", f"a region must carry one label, not {_shown(names)}", where)
    return names[0]


def _region_size(region: Mapping[str, Any], frames: _Frames, where: str) -> None:
    width, height = region.get("original_width"), region.get("original_height")
    if width is None and height is None:
        return
    w, h = _int(width), _int(height)
    if w is None or h is None:
        raise _unreadable("labelstudio", "original_width and original_height must be whole numbers", where)
    frames.check_size(where, w, h)


def _labelstudio_brush(region: Mapping[str, Any], frames: _Frames, where: str) -> Mask:
    value = region["value"]
    if value.get("format", "rle") != "rle" or not isinstance(value.get("rle"), list):
        raise _unreadable("labelstudio", "a brush region holds its mask as value.rle, a list of bytes", where)
    _region_size(region, frames, where)
    return labelstudio_brush_mask(value["rle"], frames.target.width, frames.target.height, where)


def labelstudio_brush_mask(rle: Sequence[Any], width: int, height: int, where: str = "the brush") -> Mask:
    """Label Studio's brush RLE (@thi.ng/rle-pack's format, what `labelstudio_rle` writes) as an
    (height, width) mask: painted where the alpha of the RGBA pixels it holds is at least half.

    Its bits: the value count (32), the word size less one (5), four run-length field sizes less
    one (4 each); then per chunk a flag (1: a run of one value, 0: literal values), the field's
    index (2), the chunk's length less one, and the value (or the values).

    Raises:
        CorrectionsUnreadable: not a list of bytes, cut short, or not of a width x height image.
    """
    try:
        data = bytes(rle)
    except (TypeError, ValueError) as exc:
        raise _unreadable("labelstudio", "a brush RLE is a list of numbers 0-255", where) from exc
    if len(data) * 8 < _LS_HEADER_BITS:
        raise _unreadable("labelstudio", "its brush RLE is cut short", where)
    bits = bin(int.from_bytes(data, "big") | 1 << (len(data) * 8))[3:]  # the leading 1 keeps the zeros
    count, word = int(bits[:32], 2), int(bits[32:37], 2) + 1
    sizes = [int(bits[37 + 4 * k : 41 + 4 * k], 2) + 1 for k in range(4)]
    if count != width * height * 4:
        raise _unreadable(
            "labelstudio", f"its brush RLE holds {count} values, not the {width * height * 4} of a {width}x{height} "
            "RGBA image", where,
        )
    if word != _LS_WORD_BITS:
        raise _unreadable("labelstudio", f"its brush RLE has {word}-bit values, not 8", where)
    values: list[int] = []
    lengths: list[int] = []
    p, done, end = _LS_HEADER_BITS, 0, len(bits)
    weights = 1 << np.arange(_LS_WORD_BITS - 1, -1, -1)
    while done < count:
        if p + 3 > end:
            raise _unreadable("labelstudio", "its brush RLE is cut short", where)
        run, size = bits[p] == "1", sizes[int(bits[p + 1 : p + 3], 2)]
        p += 3
        if p + size > end:
            raise _unreadable("labelstudio", "its brush RLE is cut short", where)
        n = int(bits[p : p + size], 2) + 1
        p += size
        stored = _LS_WORD_BITS if run else _LS_WORD_BITS * n
        if done + n > count or p + stored > end:
            raise _unreadable("labelstudio", "its brush RLE runs past its values, or is cut short", where)
        if run:
            values.append(int(bits[p : p + _LS_WORD_BITS], 2))
            lengths.append(n)
        else:
            chunk = np.frombuffer(bits[p : p + stored].encode("ascii"), dtype=np.uint8) - ord("0")
            values.extend((chunk.reshape(n, _LS_WORD_BITS) @ weights).tolist())
            lengths.extend([1] * n)
        p += stored
        done += n
    alpha = np.repeat(np.array(values, dtype=np.uint8), np.array(lengths, dtype=np.int64))[3::4]
    return (alpha >= _LS_ALPHA_PAINTED).reshape(height, width)


def _labelstudio_polygon(region: Mapping[str, Any], frames: _Frames, where: str) -> Mask:
    """A polygon region: its points in percent of the image, filled at the frame's size as
    Label Studio's COCO export would have it filled (pycocotools: a square from 10 % to 20 % of
    a 100-pixel frame fills pixels 10 to 19)."""
    _region_size(region, frames, where)
    points = region["value"].get("points")
    if not isinstance(points, list) or len(points) < 3:
        raise _unreadable("labelstudio", "a polygon region needs value.points, at least 3 [x, y] in percent", where)
    width, height = frames.target.width, frames.target.height
    xs, ys = [], []
    for point in points:
        x, y = (_number(point[0]), _number(point[1])) if isinstance(point, list) and len(point) == 2 else (None, None)
        if x is None or y is None:
            raise _unreadable("labelstudio", "a polygon's points are [x, y] pairs of finite numbers", where)
        xs.append(x * width / 100)
        ys.append(y * height / 100)
    _check_points(xs, ys, frames, "labelstudio", where)
    return _polygons_mask([[v for pair in zip(xs, ys, strict=True) for v in pair]], width, height)


def _annotation_age(annotation: Mapping[str, Any]) -> tuple[float, float, int]:
    updated = _timestamp(annotation.get("updated_at"))
    created = _timestamp(annotation.get("created_at"))
    ident = annotation.get("id")
    return (
        updated if updated is not None else -math.inf,
        created if created is not None else -math.inf,
        ident if isinstance(ident, int) and not isinstance(ident, bool) else -1,
    )


def _timestamp(value: Any) -> float | None:
    if not isinstance(value, str):
        return None
    try:
        when = dt.datetime.fromisoformat(value)
    except ValueError:
        return None
    return (when if when.tzinfo else when.replace(tzinfo=dt.UTC)).timestamp()


# CVAT for images / for video


def _decode_cvat(body: bytes, frames: _Frames) -> None:
    if body.startswith(b"PK"):
        with _open_zip(body, "cvat") as archive:
            found = sorted(
                (i for i in archive.infolist() if not i.is_dir() and _base_name(i.filename) == "annotations.xml"),
                key=lambda i: (i.filename.count("/"), i.filename),
            )
            if not found:
                raise _unreadable("cvat", "the zip holds no annotations.xml")
            body = _read_member(archive, found[0], "cvat", MAX_XML_BYTES)
    root = _parse_xml(body, "cvat")
    if root.tag != "annotations":
        raise _unreadable("cvat", f"it is not CVAT's XML (its root is <{_shown(root.tag)}>, not <annotations>)")
    mapping = root.find("meta/ssts_frames")
    ours = mapping is not None
    other = mapping.get("surgery") if mapping is not None else None
    if other is not None and _uuid(other) != frames.target.surgery_id:
        for k, image in enumerate(root.iterfind("image")):
            frames.unmatched(_image_entry(image, k), f"a frame of surgery {_shown(other)}")
        if root.find("track") is not None:
            frames.unmatched("the tracks", f"frames of surgery {_shown(other)}")
        return
    for k, image in enumerate(root.iterfind("image")):
        shapes = [(shape, shape.get("label")) for shape in image if shape.tag in ("mask", "polygon")]
        if not shapes and not ours:  # listed, but nobody labelled it
            continue
        entry = _image_entry(image, k)
        name = image.get("name")
        frame = _frame_of_name(name) if name is not None else None
        if frame is None and ours:
            frame = _int(image.get("id"))
        labels = frames.claim(entry, frame)
        if labels is None:
            continue
        if image.get("width") is not None or image.get("height") is not None:
            width, height = _int(image.get("width")), _int(image.get("height"))
            if width is None or height is None:
                raise _unreadable("cvat", "width and height must be whole numbers", entry)
            frames.check_size(entry, width, height)
        _paint_cvat(labels, shapes, frames, entry)
    listed: list[int] = []
    if mapping is not None and root.find("image") is None:  # our cvat-video export: its frames, empty ones too
        for k, element in enumerate(mapping.iterfind("frame")):
            frame = _int(element.get("id"))
            if frame is None:
                raise _unreadable("cvat", "a frame of <ssts_frames> without its id", f"<ssts_frames> frame[{k}]")
            listed.append(frame)
    _decode_cvat_tracks(root, listed, frames)


def _decode_cvat_tracks(root: ET.Element, listed: list[int], frames: _Frames) -> None:
    """CVAT for video: the tracks' masks and polygons by frame, those marked outside left out;
    `listed` frames without a shape are frames without a tool."""
    tracks = root.findall("track")
    if not tracks and not listed:
        return
    for tag in ("task", "job"):
        size = root.find(f"meta/{tag}/original_size")
        if size is not None:
            width, height = _int(size.findtext("width")), _int(size.findtext("height"))
            if width is not None and height is not None:
                frames.check_size("<meta> original_size", width, height)
    by_frame: dict[int, list[tuple[ET.Element, str | None]]] = {}
    ids: dict[int, list[str]] = {}
    for k, track in enumerate(tracks):
        track_id = track.get("id", str(k))
        for shape in track:
            if shape.tag not in ("mask", "polygon") or shape.get("outside") == "1":
                continue
            frame = _int(shape.get("frame"))
            if frame is None:
                raise _unreadable("cvat", f"a <{shape.tag}> without its frame", f"<track id={_shown(track_id)}>")
            by_frame.setdefault(frame, []).append((shape, track.get("label")))
            ids.setdefault(frame, []).append(track_id)
    for frame in sorted(set(by_frame) | set(listed)):
        shown = ", ".join(_shown(i) for i in ids.get(frame, [])[:5])
        entry = f"frame {frame} (tracks {shown})" if shown else f"frame {frame} of <ssts_frames>"
        labels = frames.claim(entry, frame)
        if labels is not None:
            _paint_cvat(labels, by_frame.get(frame, []), frames, entry)


def _paint_cvat(
    labels: LabelMap, shapes: list[tuple[ET.Element, str | None]], frames: _Frames, entry: str
) -> None:
    """Masks and polygons onto the frame, lowest z_order first (boxes, points, polylines and tags
    are no masks, and left out)."""
    drawn = [(s, label) for s, label in shapes if s.tag in ("mask", "polygon")]
    orders = [_int(s.get("z_order", "0")) for s, _ in drawn]
    if any(z is None for z in orders):
        raise _unreadable("cvat", "a shape's z_order must be a whole number", entry)
    for _, (shape, label) in sorted(enumerate(drawn), key=lambda item: (orders[item[0]], item[0])):
        where = f"{entry} <{shape.tag} label={_shown(label)}>"
        if label is None:
            raise _unreadable("cvat", "a shape without its label", where)
        mask = _cvat_mask(shape, frames, where) if shape.tag == "mask" else _cvat_polygon(shape, frames, where)
        value = frames.value(label, where)
        if value is not None:
            labels[mask] = value


def _cvat_mask(shape: ET.Element, frames: _Frames, where: str) -> Mask:
    """A `<mask rle left top width height>`: run lengths over the box, row by row, background first."""
    box = [_int(shape.get(k)) for k in ("left", "top", "width", "height")]
    if any(v is None for v in box):
        raise _unreadable("cvat", "a mask needs whole-number left, top, width and height", where)
    left, top, width, height = (int(v) for v in box if v is not None)
    target = frames.target
    if left < 0 or top < 0 or width < 1 or height < 1 or left + width > target.width or top + height > target.height:
        raise CorrectionsWrongSize(
            f"{where}: its box at ({left}, {top}), {width}x{height}, does not lie inside the "
            f"{target.width}x{target.height} frames of surgery {target.surgery_id}'s video; correct masks on "
            "the video's own frames",
            entry=where, size=[width, height], frame_size=[target.width, target.height],
        )
    try:
        counts = [int(c) for c in (shape.get("rle") or "").split(",")]
    except ValueError as exc:
        raise _unreadable("cvat", "a mask's rle is a comma-separated list of whole numbers", where) from exc
    crop = _runs_mask(counts, height, width, column_major=False, fmt="cvat", entry=where)
    mask = np.zeros((target.height, target.width), dtype=bool)
    mask[top : top + height, left : left + width] = crop
    return mask


def _cvat_polygon(shape: ET.Element, frames: _Frames, where: str) -> Mask:
    xs, ys = [], []
    for point in (shape.get("points") or "").split(";"):
        x, _, y = point.partition(",")
        xv, yv = _float_text(x), _float_text(y)
        if xv is None or yv is None:
            raise _unreadable("cvat", "a polygon's points are x,y;x,y;... of finite numbers", where)
        xs.append(xv)
        ys.append(yv)
    if len(xs) < 3:
        raise _unreadable("cvat", "a polygon needs at least 3 points", where)
    _check_points(xs, ys, frames, "cvat", where)
    flat = [v for pair in zip(xs, ys, strict=True) for v in pair]
    return _polygons_mask([flat], frames.target.width, frames.target.height)


def _image_entry(image: ET.Element, k: int) -> str:
    return f"<image id={_shown(image.get('id', str(k)))} name={_shown(image.get('name', ''))}>"


# Zips of PNGs: CVAT's Segmentation mask 1.1, and ours


def _decode_cvat_mask(body: bytes, frames: _Frames) -> None:
    """SegmentationClass/<name>.png per frame, coloured as labelmap.txt says. A frame that
    ImageSets/Segmentation lists without a PNG has no mask (datumaro, and so CVAT, writes none
    for it): nobody labelled it."""
    with _open_zip(body, "cvat-mask") as archive:
        members = [i for i in archive.infolist() if not i.is_dir() and not _is_junk(i.filename)]
        labelmaps = sorted(
            (i for i in members if _base_name(i.filename) == "labelmap.txt"),
            key=lambda i: (i.filename.count("/"), i.filename),
        )
        if not labelmaps:
            raise _unreadable("cvat-mask", "the zip holds no labelmap.txt (Segmentation mask 1.1 has one)")
        colors = _labelmap(_read_member(archive, labelmaps[0], "cvat-mask", MAX_MEMBER_BYTES), labelmaps[0].filename)
        pngs = [
            i for i in members
            if PurePosixPath(i.filename).parent.name == "SegmentationClass" and i.filename.lower().endswith(".png")
        ]
        for info in sorted(pngs, key=lambda i: i.filename):
            entry = _shown(info.filename)
            labels = frames.claim(entry, _frame_of_name(info.filename))
            if labels is not None:
                labels[...] = _class_png(_read_member(archive, info, "cvat-mask", MAX_MEMBER_BYTES), colors, frames,
                                         entry)


def _class_png(png: bytes, colors: Mapping[int, str | None], frames: _Frames, entry: str) -> LabelMap:
    """A SegmentationClass PNG as a label map: each pixel's colour, its label, its arm."""
    _check_png_size(png, frames, "cvat-mask", entry)
    image = cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_COLOR)
    if image is None:
        raise _unreadable("cvat-mask", "not a readable PNG", entry)
    rgb = image[..., ::-1].astype(np.int32)
    codes = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    found, inverse = np.unique(codes, return_inverse=True)
    strays = [int(c) for c in found if int(c) not in colors]
    if strays:
        known = ", ".join(f"{n or BACKGROUND} {_rgb_text(c)}" for c, n in list(colors.items())[:8])
        raise _unreadable(
            "cvat-mask", f"colours {', '.join(_rgb_text(c) for c in strays[:8])} are not in labelmap.txt ({known})",
            entry,
        )
    lut = np.zeros(found.size, dtype=np.uint8)
    for k, code in enumerate(found.tolist()):
        name = colors[code]
        if name is not None:
            lut[k] = frames.value(name, entry) or 0
    labels: LabelMap = lut[inverse.reshape(codes.shape)]
    return labels


def _labelmap(text: bytes, name: str) -> dict[int, str | None]:
    """labelmap.txt's colours (r << 16 | g << 8 | b) -> label names; None for the background.
    A label without a colour has the VOC palette's colour of its line (background first), as
    datumaro gives it."""
    colors: dict[int, str | None] = {}
    lines = [line.strip() for line in text.decode("utf-8", "replace").splitlines()]
    entries = [line for line in lines if line and not line.startswith("#")]
    for index, line in enumerate(entries):
        label, _, rest = line.partition(":")
        color_text = rest.partition(":")[0].strip()
        if color_text:
            parts = [_int(v.strip()) for v in color_text.split(",")]
            if len(parts) != 3 or any(v is None or not 0 <= v <= 255 for v in parts):
                raise _unreadable("cvat-mask", f"line {_shown(line)} has no r,g,b colour", _shown(name))
            r, g, b = (int(v) for v in parts if v is not None)
        else:
            r, g, b = voc_color(index)
        code = r << 16 | g << 8 | b
        is_background = code == 0 or label.strip().casefold() == BACKGROUND
        named = None if is_background else label.strip()
        if code in colors and colors[code] != named:
            raise _unreadable(
                "cvat-mask", f"colour {_rgb_text(code)} is given to {_shown(colors[code])} and {_shown(named)}",
                _shown(name),
            )
        colors[code] = named
    colors.setdefault(0, None)
    return colors


def _decode_png_zip(body: bytes, frames: _Frames) -> None:
    arms = len(frames.target.arms)
    with _open_zip(body, "png-zip") as archive:
        pngs = [
            i for i in archive.infolist()
            if not i.is_dir() and not _is_junk(i.filename) and i.filename.lower().endswith(".png")
        ]
        for info in sorted(pngs, key=lambda i: i.filename):
            entry = _shown(info.filename)
            labels = frames.claim(entry, _frame_of_name(info.filename))
            if labels is None:
                continue
            png = _read_member(archive, info, "png-zip", MAX_MEMBER_BYTES)
            _check_png_size(png, frames, "png-zip", entry)
            image = cv2.imdecode(np.frombuffer(png, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
            if image is None:
                raise _unreadable("png-zip", "not a readable PNG", entry)
            if image.ndim == 3:
                if not all(np.array_equal(image[..., 0], image[..., c]) for c in range(1, min(image.shape[2], 3))):
                    raise _unreadable(
                        "png-zip", "a colour PNG: the frames are single-channel label maps (0 background, i + 1 "
                        "arm i)", entry,
                    )
                image = image[..., 0]
            values = np.unique(image)
            top = int(values[-1])
            if top > arms:
                if arms == 1 and values.tolist() in ([255], [0, 255]):
                    image = image // 255  # a 0/255 mask of a one-arm surgery: our png-zip's union
                else:
                    for v in values[values > arms].tolist()[:8]:
                        frames.unknown(f"value {v}", entry)
                    continue
            labels[...] = image.astype(np.uint8)


def _open_zip(body: bytes, fmt: str) -> zipfile.ZipFile:
    if not body.startswith(b"PK"):
        raise _unreadable(fmt, "it is not a zip archive")
    try:
        archive = zipfile.ZipFile(io.BytesIO(body))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError) as exc:
        raise _unreadable(fmt, f"the zip archive is broken ({_reason(exc)})") from exc
    if len(archive.infolist()) > MAX_ZIP_MEMBERS:
        archive.close()
        raise _unreadable(fmt, f"the zip holds more than {MAX_ZIP_MEMBERS} entries")
    return archive


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, fmt: str, limit: int) -> bytes:
    """A member's bytes, never more than it declares, nor more than `limit`."""
    entry = _shown(info.filename)
    if info.file_size > limit:
        raise _unreadable(
            fmt, f"it unpacks to {info.file_size} bytes, more than this server's limit of {limit} for one file of "
            "the zip", entry,
        )
    try:
        with archive.open(info) as stream:
            data = stream.read(info.file_size + 1)
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, NotImplementedError, RuntimeError, ValueError) as exc:
        raise _unreadable(fmt, f"it cannot be read from the zip ({_reason(exc)})", entry) from exc
    if len(data) > info.file_size:
        raise _unreadable(fmt, "it unpacks to more than its declared size", entry)
    return data


def _check_png_size(png: bytes, frames: _Frames, fmt: str, entry: str) -> None:
    """The PNG's size from its header, before it is decoded (a small PNG can inflate to gigapixels)."""
    if not png.startswith(_PNG_MAGIC) or len(png) < 24 or png[12:16] != b"IHDR":
        raise _unreadable(fmt, "not a PNG", entry)
    frames.check_size(entry, int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big"))


def _is_junk(name: str) -> bool:
    """What archivers and desktops add: `__MACOSX/`, dot files."""
    parts = [p for p in name.replace("\\", "/").split("/") if p not in ("", ".", "..")]
    return not parts or any(p == "__MACOSX" or p.startswith(".") for p in parts)


def _rgb_text(code: int) -> str:
    return f"{code >> 16},{(code >> 8) & 0xFF},{code & 0xFF}"


# Shared readers


def _json(body: bytes, fmt: str) -> Any:
    try:
        return json.loads(body)
    except RecursionError as exc:
        raise _unreadable(fmt, "its JSON is nested too deep") from exc
    except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError, too many digits
        raise _unreadable(fmt, f"it is not JSON ({exc})") from exc


class _Doctype(Exception):
    pass


def _parse_xml(body: bytes, fmt: str) -> ET.Element:
    """The XML's tree, refusing any DOCTYPE (no entity can be declared, nor expanded)."""
    builder = ET.TreeBuilder()
    parser = expat.ParserCreate()
    parser.buffer_text = True

    def refuse(*_: Any) -> None:
        raise _Doctype

    parser.StartDoctypeDeclHandler = refuse
    parser.EntityDeclHandler = refuse
    parser.StartElementHandler = builder.start
    parser.EndElementHandler = builder.end
    parser.CharacterDataHandler = builder.data
    try:
        parser.Parse(body, True)
        root = builder.close()
    except _Doctype as exc:
        raise _unreadable(fmt, "its XML declares a DOCTYPE, which CVAT's XML has not") from exc
    except (expat.ExpatError, AssertionError, ValueError) as exc:
        raise _unreadable(fmt, f"it is not XML ({exc})") from exc
    return root


def _runs_mask(counts: Sequence[int], height: int, width: int, *, column_major: bool, fmt: str, entry: str) -> Mask:
    """Alternating run lengths, background first, over height x width pixels, as a mask."""
    total = height * width
    if any(c < 0 for c in counts) or len(counts) > total + 1 or sum(counts) != total:
        raise _unreadable(
            fmt, f"its RLE counts must be whole numbers >= 0 adding up to {height}x{width} = {total} pixels", entry
        )
    values = np.zeros(len(counts), dtype=bool)
    values[1::2] = True
    flat = np.repeat(values, np.array(counts, dtype=np.int64))
    return flat.reshape(width, height).T if column_major else flat.reshape(height, width)


def _check_points(xs: Sequence[float], ys: Sequence[float], frames: _Frames, fmt: str, where: str) -> None:
    width, height = frames.target.width, frames.target.height
    margin_x, margin_y = _POLYGON_MARGIN * width, _POLYGON_MARGIN * height
    if any(not -margin_x <= x <= width + margin_x for x in xs) or any(not -margin_y <= y <= height + margin_y
                                                                       for y in ys):
        raise _unreadable(fmt, f"a polygon's points lie far outside the {width}x{height} frame", where)


def _frame_of_name(name: str) -> int | None:
    """The frame a file or image name gives: `frame_000123` (after any prefix) or `000123`,
    with any extension and folders."""
    base = _base_name(name)
    stem, dot, suffix = base.rpartition(".")
    if not dot or not suffix.isalnum():
        stem = base
    found = _FRAME_STEM.match(stem)
    if found is None:
        return None
    return int(found.group(1) or found.group(2))


def _base_name(name: str) -> str:
    return name.replace("\\", "/").rsplit("/", 1)[-1]


def _int(value: Any) -> int | None:
    """A whole number from JSON or XML text (12, 12.0, "12"); None for anything else."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return int(value) if value.is_integer() else None
    if isinstance(value, str):
        text = value.strip()
        if text.isascii() and text.isdigit() and len(text) <= 18:
            return int(text)
        number = _float_text(text)
        return int(number) if number is not None and number.is_integer() else None
    return None


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    number = float(value)
    return number if math.isfinite(number) else None


def _float_text(text: str) -> float | None:
    try:
        number = float(text) if len(text) <= 40 else math.nan
    except ValueError:
        return None
    return number if math.isfinite(number) else None


def _is_id(value: Any) -> bool:
    return (isinstance(value, int) and not isinstance(value, bool)) or isinstance(value, str)


def _uuid(text: str) -> uuid.UUID | None:
    try:
        return uuid.UUID(text)
    except ValueError:
        return None


def _shown(value: Any) -> str:
    """A value of the file, quoted for a message: printable, and cut short."""
    text = value if isinstance(value, str) else json.dumps(value, default=str)
    text = "".join(c if c.isprintable() else "?" for c in text)
    text = text if len(text) <= _SHOWN_CHARS else text[: _SHOWN_CHARS - 3] + "..."
    return repr(text) if isinstance(value, str) else text


def _reason(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


_DECODERS: dict[str, Callable[[bytes, _Frames], None]] = {
    "coco": _decode_coco,
    "labelstudio": _decode_labelstudio,
    "cvat": _decode_cvat,
    "cvat-mask": _decode_cvat_mask,
    "png-zip": _decode_png_zip,
}
assert tuple(_DECODERS) == FORMATS


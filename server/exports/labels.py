"""What every export names the same way: frames, label ids and their colours, and the label map
of a frame rebuilt from its encodings."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from pycocotools import mask as coco_mask

from .store import SegmentationEncodings

BACKGROUND = "background"


def frame_name(index: int) -> str:
    """The name of a 0-based frame in the labelling exports, as CVAT names a video task's
    frames: `frame_000123` (`frame_{:06d}`)."""
    return f"frame_{index:06d}"


def index_width(frame_count: int, at_least: int) -> int:
    """Digits of a zero-padded frame index that sorts for every frame of the video."""
    return max(at_least, len(str(max(frame_count - 1, 0))))


def voc_color(index: int) -> tuple[int, int, int]:
    """Colour `index` of the PASCAL VOC palette (0 black, 1 (128, 0, 0), 2 (0, 128, 0), ...):
    the palette datumaro and CVAT give labels, and instances, by their index."""
    r = g = b = 0
    for shift in range(7, -1, -1):
        r |= (index & 1) << shift
        g |= ((index >> 1) & 1) << shift
        b |= ((index >> 2) & 1) << shift
        index >>= 3
    return r, g, b


def label_ids(enc: SegmentationEncodings) -> dict[int, str]:
    """Label map values and names: 0 background, i + 1 the segmentation's label i (arm i, or
    "tool" for a binary segmentation)."""
    return {0: BACKGROUND, **{i + 1: name for i, name in enumerate(enc.labels)}}


def label_map(enc: SegmentationEncodings, index: int) -> NDArray[np.uint8]:
    """Frame `index` as (H, W) uint8: 0 background, i + 1 where label i is. Decoded from the
    encodings' COCO RLEs, which hold each label's pixels exactly (labels never overlap)."""
    out = np.zeros((enc.height, enc.width), dtype=np.uint8)
    for value, part in enumerate(enc.frames[index].parts, start=1):
        if part.coco.area:
            rle = {"size": list(part.coco.size), "counts": part.coco.counts.encode("ascii")}
            out[coco_mask.decode(rle).astype(bool)] = value
    return out


def paint(labels: NDArray[np.uint8], colors: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """A label map painted with `colors` (one RGB row per value): (H, W, 3) uint8."""
    painted: NDArray[np.uint8] = colors[labels]
    return painted

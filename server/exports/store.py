"""A segmentation's per-frame export encodings, and their stored form (one JSON file per segmentation).

The segment job computes them as it saves the masks (`encode_frame`, `dump`) and stores the
file under `segmentations.encodings_key`; the first export of a segmentation saved before
that existed computes and stores them then. An export reads this one file instead of
decoding every mask PNG.
"""

from __future__ import annotations

import base64
import json
import uuid
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .encodings import CocoRle, CvatRle, coco_rle, cvat_rle, labelstudio_rle

STORE_FORMAT = 1


@dataclass(frozen=True)
class FrameEncoding:
    """One frame's mask in every format; the Label Studio and CVAT RLEs are None for an empty mask."""

    index: int
    timestamp_s: float
    score: float | None
    png: bytes  # the 0/255 PNG
    coco: CocoRle
    labelstudio: list[int] | None
    cvat: CvatRle | None


@dataclass(frozen=True)
class SegmentationEncodings:
    segmentation_id: uuid.UUID
    version: int
    model_id: uuid.UUID | None
    width: int
    height: int
    frames: dict[int, FrameEncoding]


def encode_frame(
    index: int, png: bytes, mask255: NDArray[np.uint8], score: float | None, timestamp_s: float
) -> FrameEncoding:
    """The frame's encodings from its (H, W) 0/255 mask and the PNG stored for it."""
    tool = mask255 != 0
    return FrameEncoding(
        index=index,
        timestamp_s=timestamp_s,
        score=score,
        png=png,
        coco=coco_rle(tool),
        labelstudio=labelstudio_rle(mask255) if tool.any() else None,
        cvat=cvat_rle(tool),
    )


def dump(frames: list[FrameEncoding], width: int, height: int) -> bytes:
    doc = {
        "format": STORE_FORMAT,
        "width": width,
        "height": height,
        "frames": [
            {
                "index": f.index,
                "timestamp_s": f.timestamp_s,
                "score": f.score,
                "png": base64.b64encode(f.png).decode("ascii"),
                "coco": {"counts": f.coco.counts, "size": list(f.coco.size), "area": f.coco.area,
                         "bbox": list(f.coco.bbox)},
                "labelstudio": f.labelstudio,
                "cvat": None if f.cvat is None else {
                    "counts": list(f.cvat.counts), "left": f.cvat.left, "top": f.cvat.top,
                    "width": f.cvat.width, "height": f.cvat.height,
                },
            }
            for f in sorted(frames, key=lambda f: f.index)
        ],
    }
    return json.dumps(doc, separators=(",", ":")).encode()


def load(
    data: bytes, segmentation_id: uuid.UUID, version: int, model_id: uuid.UUID | None
) -> SegmentationEncodings | None:
    """The stored encodings; None when the file is of another format (then they are computed again)."""
    doc: dict[str, Any] = json.loads(data)
    if doc.get("format") != STORE_FORMAT:
        return None
    frames: dict[int, FrameEncoding] = {}
    for f in doc["frames"]:
        coco, cvat = f["coco"], f["cvat"]
        frames[int(f["index"])] = FrameEncoding(
            index=int(f["index"]),
            timestamp_s=float(f["timestamp_s"]),
            score=f["score"],
            png=base64.b64decode(f["png"]),
            coco=CocoRle(counts=coco["counts"], size=(coco["size"][0], coco["size"][1]), area=coco["area"],
                         bbox=(coco["bbox"][0], coco["bbox"][1], coco["bbox"][2], coco["bbox"][3])),
            labelstudio=f["labelstudio"],
            cvat=None if cvat is None else CvatRle(
                counts=tuple(cvat["counts"]), left=cvat["left"], top=cvat["top"], width=cvat["width"],
                height=cvat["height"],
            ),
        )
    return SegmentationEncodings(
        segmentation_id=segmentation_id, version=version, model_id=model_id,
        width=int(doc["width"]), height=int(doc["height"]), frames=frames,
    )

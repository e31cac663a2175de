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

STORE_FORMAT = 2  # 2: one part per label (arm); 1 (one "tool" part) is computed again


@dataclass(frozen=True)
class PartEncoding:
    """One label's (arm's) mask of a frame; the Label Studio and CVAT RLEs are None when empty."""

    coco: CocoRle
    labelstudio: list[int] | None
    cvat: CvatRle | None
    score: float | None


@dataclass(frozen=True)
class FrameEncoding:
    """One frame's masks in every format: the 0/255 PNG of all arms together, and per label
    (in `SegmentationEncodings.labels` order) its RLEs."""

    index: int
    timestamp_s: float
    score: float | None
    png: bytes  # the 0/255 PNG of the union
    parts: tuple[PartEncoding, ...]


@dataclass(frozen=True)
class SegmentationEncodings:
    segmentation_id: uuid.UUID
    version: int
    model_id: uuid.UUID | None
    width: int
    height: int
    labels: tuple[str, ...]  # the categories: the arms' names (or "tool" for a binary segmentation)
    frames: dict[int, FrameEncoding]
    # The verdict on the calibration whose labels trained the model (calibration_id, version, verdict,
    # reasons): the exports' metadata carries it. Not stored in the file: read beside it.
    calibration_quality: dict[str, Any] | None = None


def encode_frame(
    index: int,
    png: bytes,
    parts: list[NDArray[np.bool_]],
    score: float | None,
    timestamp_s: float,
    part_scores: list[float | None] | None = None,
) -> FrameEncoding:
    """The frame's encodings from its per-label boolean masks and the union's 0/255 PNG."""
    scores = part_scores if part_scores is not None else [score] * len(parts)
    encoded = []
    for tool, part_score in zip(parts, scores, strict=True):
        has_tool = bool(tool.any())
        encoded.append(PartEncoding(
            coco=coco_rle(tool),
            labelstudio=labelstudio_rle(tool.astype(np.uint8) * 255) if has_tool else None,
            cvat=cvat_rle(tool),
            score=part_score,
        ))
    return FrameEncoding(index=index, timestamp_s=timestamp_s, score=score, png=png, parts=tuple(encoded))


def dump(frames: list[FrameEncoding], width: int, height: int, labels: tuple[str, ...]) -> bytes:
    doc = {
        "format": STORE_FORMAT,
        "width": width,
        "height": height,
        "labels": list(labels),
        "frames": [
            {
                "index": f.index,
                "timestamp_s": f.timestamp_s,
                "score": f.score,
                "png": base64.b64encode(f.png).decode("ascii"),
                "parts": [_dump_part(p) for p in f.parts],
            }
            for f in sorted(frames, key=lambda f: f.index)
        ],
    }
    return json.dumps(doc, separators=(",", ":")).encode()


def _dump_part(part: PartEncoding) -> dict[str, Any]:
    coco, cvat = part.coco, part.cvat
    return {
        "coco": {"counts": coco.counts, "size": list(coco.size), "area": coco.area, "bbox": list(coco.bbox)},
        "labelstudio": part.labelstudio,
        "cvat": None if cvat is None else {
            "counts": list(cvat.counts), "left": cvat.left, "top": cvat.top, "width": cvat.width,
            "height": cvat.height,
        },
        "score": part.score,
    }


def _load_part(doc: dict[str, Any]) -> PartEncoding:
    coco, cvat = doc["coco"], doc["cvat"]
    return PartEncoding(
        coco=CocoRle(counts=coco["counts"], size=(coco["size"][0], coco["size"][1]), area=coco["area"],
                     bbox=(coco["bbox"][0], coco["bbox"][1], coco["bbox"][2], coco["bbox"][3])),
        labelstudio=doc["labelstudio"],
        cvat=None if cvat is None else CvatRle(
            counts=tuple(cvat["counts"]), left=cvat["left"], top=cvat["top"], width=cvat["width"],
            height=cvat["height"],
        ),
        score=doc["score"],
    )


def load(
    data: bytes, segmentation_id: uuid.UUID, version: int, model_id: uuid.UUID | None
) -> SegmentationEncodings | None:
    """The stored encodings; None when the file is of another format (then they are computed again)."""
    doc: dict[str, Any] = json.loads(data)
    if doc.get("format") != STORE_FORMAT:
        return None
    frames = {
        int(f["index"]): FrameEncoding(
            index=int(f["index"]),
            timestamp_s=float(f["timestamp_s"]),
            score=f["score"],
            png=base64.b64decode(f["png"]),
            parts=tuple(_load_part(p) for p in f["parts"]),
        )
        for f in doc["frames"]
    }
    return SegmentationEncodings(
        segmentation_id=segmentation_id, version=version, model_id=model_id,
        width=int(doc["width"]), height=int(doc["height"]), labels=tuple(doc["labels"]), frames=frames,
    )

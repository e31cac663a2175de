"""Our `cvat` export read back, as the mask shapes CVAT's REST API takes: no numpy, no SDK.

A `<mask rle="r0, r1, ..." left top width height>` of CVAT for images 1.1 and a shape of type
"mask" of the API hold the same run lengths (over the box, row by row, starting with
background); the shape appends the box's corners, right and bottom inclusive:
`[r0, r1, ..., left, top, left + width - 1, top + height - 1]`. That is how CVAT's own
importer turns the XML into shapes (`cvat/apps/dataset_manager/formats/cvat.py`) and what
`cvat_sdk.masks.encode_mask` writes and `decode_mask` reads.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

# The names of our frames (and of a CVAT video task's frames): the 0-based index, 6 digits.
_FRAME_NAME = re.compile(r"^frame_(\d+)(?:\.[A-Za-z0-9]+)?$")


def frame_name(index: int) -> str:
    return f"frame_{index:06d}"


def frame_index(name: str) -> int | None:
    """The 0-based index of a frame named `frame_NNNNNN` (an extension and folders allowed),
    or None for any other name."""
    match = _FRAME_NAME.match(name.replace("\\", "/").rsplit("/", 1)[-1])
    return int(match.group(1)) if match else None


@dataclass(frozen=True)
class MaskShape:
    """One arm's mask on one frame, as CVAT's crop RLE over its tight box."""

    frame: int
    label: str
    counts: tuple[int, ...]
    left: int
    top: int
    width: int
    height: int

    def points(self) -> list[int]:
        """The `points` of a CVAT shape of type "mask"."""
        return [*self.counts, self.left, self.top, self.left + self.width - 1, self.top + self.height - 1]


@dataclass(frozen=True)
class ExportedMasks:
    """What a `cvat` export holds: its labels (one per arm), the frames it lists (each with
    its size), and the masks of the frames that show an arm."""

    labels: list[str]
    frames: dict[int, tuple[int, int]]  # frame -> (width, height)
    masks: list[MaskShape]


def read_export(path: str | os.PathLike[str]) -> ExportedMasks:
    """Read a `cvat` export (CVAT for images 1.1 XML as the SSTS server writes it)."""
    root = ET.parse(path).getroot()
    labels = [el.findtext("name") or "" for el in root.iterfind("meta/task/labels/label")]
    frames: dict[int, tuple[int, int]] = {}
    masks: list[MaskShape] = []
    for image in root.iterfind("image"):
        frame = int(image.attrib["id"])
        frames[frame] = (int(image.attrib["width"]), int(image.attrib["height"]))
        for mask in image.iterfind("mask"):
            a = mask.attrib
            masks.append(
                MaskShape(
                    frame=frame,
                    label=a["label"],
                    counts=tuple(int(c) for c in a["rle"].split(",")),
                    left=int(a["left"]),
                    top=int(a["top"]),
                    width=int(a["width"]),
                    height=int(a["height"]),
                )
            )
    return ExportedMasks(labels, frames, masks)

"""The `dataset` export: frames and label maps side by side, as segmentation research code loads them.

    labelmap.json              {"0": "background", "1": "left", "2": "right"}
    colormap.json              {"0": [0, 0, 0], "1": [128, 0, 0], ...}  (RGB, for viewing)
    frames.json                the index: each frame's 0-based index, timestamp and files
    rgb/000000000.png          the video's frame, RGB, lossless, on the uploaded pixel grid
    segmentation/000000000.png its label map: uint8, 0 background, i + 1 arm i

Names are the 0-based frame index zero-padded to 9 digits, more when the video has more frames,
so that they sort. The frames are decoded in one pass and written one at a time: the archive
goes to a file, never whole into memory.
"""

from __future__ import annotations

import json
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ssts_engine import io

from .archives import zip_info, zip_writer
from .frames import iter_frames
from .labels import index_width, label_ids, label_map, voc_color
from .store import SegmentationEncodings

NAME_DIGITS = 9


def write_dataset(
    write: Callable[[bytes], Any],
    enc: SegmentationEncodings,
    frames: list[int],
    *,
    surgery_id: uuid.UUID,
    video: Path,
    timestamps: NDArray[np.float64],
    frame_count: int,
) -> None:
    """Write the dataset zip of `frames` through `write`."""
    width = index_width(frame_count, NAME_DIGITS)
    files = {i: f"{i:0{width}d}.png" for i in frames}
    ids = label_ids(enc)
    index = {
        "surgery_id": str(surgery_id),
        "segmentation_id": str(enc.segmentation_id),
        "segmentation_version": enc.version,
        "frame_numbering": "0-based",
        "width": enc.width,
        "height": enc.height,
        "frames": [
            {"index": i, "timestamp_s": enc.frames[i].timestamp_s, "rgb": f"rgb/{files[i]}",
             "segmentation": f"segmentation/{files[i]}"}
            for i in frames
        ],
    }
    with zip_writer(write) as archive:
        archive.writestr(zip_info("labelmap.json"), json.dumps({str(v): name for v, name in ids.items()}, indent=1))
        archive.writestr(zip_info("colormap.json"), json.dumps({str(v): voc_color(v) for v in ids}, indent=1))
        archive.writestr(zip_info("frames.json"), json.dumps(index, indent=1))
        for i, rgb in iter_frames(video, frames, timestamps):
            if rgb.shape[:2] != (enc.height, enc.width):  # the masks' grid is the video's
                raise ValueError(f"frame {i} is {rgb.shape[1]}x{rgb.shape[0]}, its mask {enc.width}x{enc.height}")
            archive.writestr(zip_info(f"rgb/{files[i]}"), io.encode_png(rgb))
            archive.writestr(zip_info(f"segmentation/{files[i]}"), io.encode_png(label_map(enc, i)))

"""Mask encodings of the labelling formats, one mask at a time.

- COCO: pycocotools' compressed RLE (column-major runs; `mask.encode` wants Fortran-ordered
  uint8), with its area and bbox.
- Label Studio brush: the bit-packed RLE of `label_studio_converter.brush.mask2rle` (over the
  RGBA-repeated 0/255 pixels, row-major), as a list of plain ints; the same bytes as the
  converter's, built run by run instead of pixel by pixel.
- CVAT for images 1.1: run lengths over the mask's bounding-box crop, row-major, starting
  with background (a leading 0 when the crop starts on the tool); runs sum to width x height.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pycocotools import mask as coco_mask

# Label Studio's RLE header: word size 8 bits, run-length field sizes 3, 4, 8 and 16 bits.
_LS_RUN_BITS = (3, 4, 8, 16)
_LS_HEADER_TAIL = f"{8 - 1:05b}" + "".join(f"{b - 1:04b}" for b in _LS_RUN_BITS)
_LS_LONGEST = 2**16


@dataclass(frozen=True)
class CocoRle:
    counts: str
    size: tuple[int, int]  # (height, width)
    area: int
    bbox: tuple[float, float, float, float]  # x, y, width, height


@dataclass(frozen=True)
class CvatRle:
    counts: tuple[int, ...]
    left: int
    top: int
    width: int
    height: int


def _runs(flat: NDArray[Any]) -> tuple[NDArray[np.int64], NDArray[Any]]:
    """Run lengths and values of a 1-D array."""
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    starts = np.concatenate(([0], change))
    lengths = np.diff(np.append(starts, flat.size))
    return lengths.astype(np.int64), flat[starts]


def coco_rle(tool: NDArray[np.bool_]) -> CocoRle:
    """The (H, W) boolean mask as COCO compressed RLE."""
    rle = coco_mask.encode(np.asfortranarray(tool, dtype=np.uint8))
    x, y, w, h = (float(v) for v in coco_mask.toBbox(rle))
    height, width = (int(v) for v in rle["size"])
    return CocoRle(
        counts=rle["counts"].decode("ascii"), size=(height, width), area=int(coco_mask.area(rle)), bbox=(x, y, w, h)
    )


def labelstudio_rle(mask255: NDArray[np.uint8]) -> list[int]:
    """The (H, W) 0/255 uint8 mask in Label Studio's brush RLE (what `mask2rle` returns)."""
    flat = np.ascontiguousarray(mask255, dtype=np.uint8).ravel()
    parts = [f"{flat.size * 4:032b}", _LS_HEADER_TAIL]
    lengths, values = _runs(flat)
    for pixels, value in zip(lengths.tolist(), values.tolist(), strict=True):
        length = pixels * 4  # each pixel is four values: R, G, B, alpha
        word = f"{value:08b}"
        while length > _LS_LONGEST:
            parts.append("111" + "1" * 16 + word)
            length -= _LS_LONGEST
        if length == 1:
            parts.append("000000" + word)
        elif length <= 8:
            parts.append(f"100{length - 1:03b}{word}")
        elif length <= 16:
            parts.append(f"101{length - 1:04b}{word}")
        elif length <= 256:
            parts.append(f"110{length - 1:08b}{word}")
        else:
            parts.append(f"111{length - 1:016b}{word}")
    bits = "".join(parts)
    bits += "0" * (8 - len(bits) % 8)  # as the converter: always pads, a whole zero byte if aligned
    return list(int(bits, 2).to_bytes(len(bits) // 8, "big"))


def cvat_rle(tool: NDArray[np.bool_]) -> CvatRle | None:
    """CVAT's cropped RLE of the (H, W) boolean mask; None when the mask is empty."""
    rows = np.flatnonzero(tool.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(tool.any(axis=0))
    top, bottom, left, right = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    crop = tool[top:bottom, left:right].ravel()
    lengths, values = _runs(crop)
    counts = lengths.tolist()
    if bool(values[0]):
        counts.insert(0, 0)  # runs start with background
    return CvatRle(counts=tuple(counts), left=left, top=top, width=right - left, height=bottom - top)

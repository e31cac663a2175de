"""Mask encodings of the labelling formats, one mask at a time.

- COCO: pycocotools' compressed RLE (column-major runs; `mask.encode` wants Fortran-ordered
  uint8), with its area and bbox.
- Label Studio brush: the bit-packed RLE of `label_studio_converter.brush.mask2rle` (over the
  RGBA-repeated 0/255 pixels, row-major), as a list of plain ints, built run by run, with
  run-length field sizes fitted to each mask.
- CVAT for images 1.1: run lengths over the mask's bounding-box crop, row-major, starting
  with background (a leading 0 when the crop starts on the tool); runs sum to width x height.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pycocotools import mask as coco_mask

# Label Studio's brush RLE (@thi.ng/rle-pack's format): a header of the value count (32 bits),
# the word size less one (5 bits) and four run-length field sizes less one (4 bits each),
# then per run a flag bit, the field's index (2 bits), the length less one, and the value.
# Decoders read the field sizes from the header; Label Studio's own encoder uses 3, 4, 8 and 16.
_LS_WORD_BITS = 8
_LS_RUN_FIELD_BITS = 16  # the format's widest field
_LS_FIELD_SETS = np.array(list(itertools.combinations(range(1, _LS_RUN_FIELD_BITS + 1), 4)), dtype=np.int64)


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
    """The (H, W) 0/255 uint8 mask in Label Studio's brush RLE, as a list of plain ints: what
    `mask2rle` encodes (the RGBA-repeated pixels, row-major), with the run-length field sizes
    chosen for this mask's runs (`_field_sizes`): about 14% fewer bytes than the fixed 3, 4, 8,
    16 on surgical masks; `decode_rle` and Label Studio's editor read them from the header."""
    flat = np.ascontiguousarray(mask255, dtype=np.uint8).ravel()
    lengths, values = _runs(flat)
    lengths = lengths * 4  # each pixel is four values: R, G, B, alpha
    sizes = _field_sizes(lengths)
    longest = 2 ** sizes[-1]
    parts = [f"{flat.size * 4:032b}", f"{_LS_WORD_BITS - 1:05b}", *(f"{b - 1:04b}" for b in sizes)]
    for length, value in zip(lengths.tolist(), values.tolist(), strict=True):
        word = f"{value:08b}"
        while length > longest:
            parts.append(f"111{longest - 1:0{sizes[-1]}b}{word}")
            length -= longest
        if length == 1:
            parts.append(f"000{0:0{sizes[0]}b}{word}")  # a single value, not a run
            continue
        index = next(k for k, bits in enumerate(sizes) if length <= 2**bits)
        parts.append(f"1{index:02b}{length - 1:0{sizes[index]}b}{word}")
    bits = "".join(parts)
    bits += "0" * (8 - len(bits) % 8)  # as the converter: always pads, a whole zero byte if aligned
    return list(int(bits, 2).to_bytes(len(bits) // 8, "big"))


def _field_sizes(lengths: NDArray[np.int64]) -> tuple[int, int, int, int]:
    """The four run-length field sizes (bits) that encode these runs in the fewest bits. Each
    set is costed from a histogram of the bits each run needs; runs longer than a set's widest
    field are split into whole fields and a remainder, as the encoder does."""
    best_cost, best = None, (3, 4, 8, 16)
    for widest in range(4, _LS_RUN_FIELD_BITS + 1):
        sets = _LS_FIELD_SETS[_LS_FIELD_SETS[:, 3] == widest]  # (sets, 4)
        full = (lengths - 1) // 2**widest
        rest = lengths - full * 2**widest
        need = np.zeros(rest.shape, dtype=np.int64)
        need[rest > 1] = np.ceil(np.log2(rest[rest > 1])).astype(np.int64)
        histogram = np.bincount(need, minlength=widest + 1)  # how many runs need 0..widest bits
        # For each set and need, the narrowest of the set's fields that holds the run.
        holds = sets[:, None, :] >= np.arange(widest + 1)[None, :, None]  # (sets, need, 4)
        narrowest = np.where(holds, sets[:, None, :], widest).min(axis=2)  # (sets, need)
        cost = (narrowest + 3 + _LS_WORD_BITS) @ histogram + int(full.sum()) * (3 + widest + _LS_WORD_BITS)
        k = int(np.argmin(cost))
        if best_cost is None or cost[k] < best_cost:
            best_cost, best = int(cost[k]), (int(sets[k, 0]), int(sets[k, 1]), int(sets[k, 2]), int(widest))
    return best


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

"""The encoders against the tools' own code: Label Studio's converter and pycocotools (no HTTP)."""

from __future__ import annotations

import numpy as np
import pytest
from label_studio_converter.brush import decode_rle, mask2rle
from numpy.typing import NDArray
from pycocotools import mask as coco_mask

from server.exports.encodings import coco_rle, cvat_rle, labelstudio_rle


def decode_cvat(
    counts: list[int], left: int, top: int, width: int, height: int, shape: tuple[int, ...]
) -> NDArray[np.bool_]:
    """CVAT's cropped RLE, decoded independently: alternating runs (background first) over the
    row-major crop, pasted at (left, top)."""
    assert sum(counts) == width * height
    crop = np.zeros(width * height, dtype=bool)
    position, value = 0, False
    for run in counts:
        crop[position : position + run] = value
        position += run
        value = not value
    out = np.zeros(shape, dtype=bool)
    out[top : top + height, left : left + width] = crop.reshape(height, width)
    return out


def masks() -> list[NDArray[np.bool_]]:
    rng = np.random.default_rng(7)
    out = [rng.random((h, w)) < p for (h, w) in ((1, 1), (5, 7), (48, 64), (120, 90)) for p in (0.0, 0.02, 0.5, 1.0)]
    big = np.zeros((300, 400), dtype=bool)  # runs longer than 2**16 values (Label Studio splits them)
    big[200:260, 10:390] = True
    return [*out, big, np.zeros((300, 400), dtype=bool)]


@pytest.mark.parametrize("mask", masks(), ids=lambda m: f"{m.shape}-{int(m.sum())}")
def test_labelstudio_rle_decodes_with_the_converter(mask: NDArray[np.bool_]) -> None:
    mask255 = mask.astype(np.uint8) * 255
    ours = labelstudio_rle(mask255)
    assert all(type(v) is int and 0 <= v <= 255 for v in ours)
    decoded = decode_rle(ours).reshape(*mask.shape, 4)
    assert np.array_equal(decoded, np.repeat(mask255[..., None], 4, axis=2))  # R, G, B and alpha
    assert len(ours) <= len(mask2rle(mask255))  # never longer than Label Studio's own encoder's


def test_labelstudio_rle_fits_its_field_sizes_to_the_runs() -> None:
    """A tool across a 760 px wide frame: runs of hundreds to thousands of values, which the
    fixed sizes (3, 4, 8, 16) store in 16-bit fields; the header names narrower ones."""
    mask255 = np.zeros((570, 760), dtype=np.uint8)
    rows = np.arange(570)
    for y in rows[100:500]:
        mask255[y, 300 + y // 4 : 340 + y // 4] = 255
    ours = labelstudio_rle(mask255)
    header = int.from_bytes(bytes(ours[:7]), "big") >> (56 - 53)  # the first 53 bits
    sizes = [((header >> (12 - 4 * k)) & 0xF) + 1 for k in range(4)]
    assert sizes != [3, 4, 8, 16] and sizes == sorted(sizes)
    assert len(ours) < 0.95 * len(mask2rle(mask255))
    assert np.array_equal(decode_rle(ours).reshape(570, 760, 4)[..., 3], mask255)


@pytest.mark.parametrize("mask", masks(), ids=lambda m: f"{m.shape}-{int(m.sum())}")
def test_coco_rle_decodes_with_pycocotools(mask: NDArray[np.bool_]) -> None:
    rle = coco_rle(mask)
    back = coco_mask.decode({"size": list(rle.size), "counts": rle.counts.encode()})
    assert np.array_equal(back.astype(bool), mask)
    assert rle.area == int(mask.sum())


@pytest.mark.parametrize("mask", masks(), ids=lambda m: f"{m.shape}-{int(m.sum())}")
def test_cvat_rle_round_trips(mask: NDArray[np.bool_]) -> None:
    rle = cvat_rle(mask)
    if not mask.any():
        assert rle is None
        return
    assert rle is not None
    back = decode_cvat(list(rle.counts), rle.left, rle.top, rle.width, rle.height, mask.shape)
    assert np.array_equal(back, mask)
    ys, xs = np.nonzero(mask)
    assert (rle.left, rle.top, rle.width, rle.height) == (xs.min(), ys.min(), np.ptp(xs) + 1, np.ptp(ys) + 1)


def test_cvat_rle_starts_with_background() -> None:
    mask = np.zeros((4, 5), dtype=bool)
    mask[1:3, 1:4] = True
    mask[2, 1] = False
    rle = cvat_rle(mask)
    assert rle is not None and (rle.left, rle.top, rle.width, rle.height) == (1, 1, 3, 2)
    assert rle.counts == (0, 3, 1, 2)  # the crop starts on the tool: a leading 0
    mask[2, 1], mask[1, 1] = True, False
    again = cvat_rle(mask)
    assert again is not None and again.counts == (1, 5)


def test_the_cache_builds_a_segmentation_once_for_concurrent_requests() -> None:
    import threading
    import time
    import uuid

    from server.exports.service import EncodingCache, SegmentationEncodings

    cache = EncodingCache(segmentations=2)
    calls = []

    def build() -> SegmentationEncodings:
        calls.append(1)
        time.sleep(0.05)
        return SegmentationEncodings(uuid.uuid4(), 1, None, 1, 1, ("tool",), {})

    key = uuid.uuid4()
    results: list[SegmentationEncodings] = []
    threads = [threading.Thread(target=lambda: results.append(cache.encodings(key, build))) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and len({id(r) for r in results}) == 1
    for _ in range(3):  # the LRU keeps two
        cache.encodings(uuid.uuid4(), build)
    cache.encodings(key, build)
    assert len(calls) == 5

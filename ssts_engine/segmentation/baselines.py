"""The paper's "Grabcut" baseline (Table II): GrabCut on each frame, seeded by the projection at T*.

The seed is the calibration cost's trimap (`grabcut_cost.trimap`: 7x7 erosion sure tool,
projection probable tool, 24x24 dilation probable background, the rest sure background)
and the answer is GrabCut's foreground. It shows what the network adds: where the
projection lies off the tool, GrabCut has no way back to it.

The same GrabCut, run on the calibration frames, also refines the training labels
(`grabcut_labels`, beyond the paper): there the projection at T* lies close to the tool,
and GrabCut snaps its edges to the image's (measured in docs/benchmarks.md).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
from numpy.typing import NDArray

from .._checks import check_binary_mask, check_image, check_same_grid, check_scale, reduced_size, shrink
from ..grabcut_cost import GrabCutSettings, grabcut_score

Mask = NDArray[np.uint8]


def grabcut_baseline(
    image_rgb: NDArray[np.uint8],
    projection: NDArray[np.uint8],
    settings: GrabCutSettings = GrabCutSettings(),
    scale: float = 1.0,
) -> Mask:
    """GrabCut's 0/1 tool mask (H, W) uint8 of one frame.

    Args:
        image_rgb: The frame (H, W, 3), uint8 RGB.
        projection: The tool's projection at T* on the same grid (H, W), 0/1.
        settings: Iterations and optional crop; the defaults are the paper's (5, full frame).
        scale: GrabCut runs on the frame reduced by this factor (kernels shrink with it)
            and the mask is resized back; 0.5 is about 5x faster (see FACTS.md).

    An empty projection gives an empty mask; one covering the whole frame leaves GrabCut
    no background to learn from and is returned as it is.
    """
    check_image(image_rgb)
    check_binary_mask(projection, "projection")
    check_same_grid(projection, image_rgb.shape[:2], "projection", "image")
    check_scale(scale)
    seed = projection.astype(np.uint8)
    size = reduced_size(seed.shape, scale)
    # Area-averaged then thresholded, so that the reduced seed keeps the tool's width.
    small_seed = (shrink(seed.astype(np.float32), size) >= 0.5).astype(np.uint8)
    if not small_seed.any():
        return np.zeros_like(seed)
    if small_seed.all():
        return np.ones_like(seed)
    image_bgr = cv2.cvtColor(np.ascontiguousarray(shrink(image_rgb, size)), cv2.COLOR_RGB2BGR)
    segmentation = grabcut_score(image_bgr, small_seed, settings, scale).segmentation
    if segmentation.shape == seed.shape:
        return segmentation
    full = cv2.resize(segmentation.astype(np.float32), (seed.shape[1], seed.shape[0]), interpolation=cv2.INTER_LINEAR)
    return (full >= 0.5).astype(np.uint8)


def grabcut_labels(
    images_rgb: Sequence[NDArray[np.uint8]], projections: Sequence[NDArray[np.uint8]], seed: int = 0
) -> list[Mask]:
    """`grabcut_baseline` (the paper's settings) of each frame, on all cores, reproducibly.

    `seed` starts GrabCut's colour models in every frame (`GrabCutSettings.rng_seed`), so
    the labels do not depend on the order or the thread they ran on.
    """
    settings = GrabCutSettings(rng_seed=seed)

    def one(pair: tuple[NDArray[np.uint8], NDArray[np.uint8]]) -> Mask:
        return grabcut_baseline(pair[0], pair[1], settings)

    # cv2.grabCut releases the interpreter lock: threads run frames side by side.
    with ThreadPoolExecutor(max_workers=max(1, min(len(images_rgb), os.cpu_count() or 1))) as pool:
        return list(pool.map(one, zip(images_rgb, projections, strict=True)))

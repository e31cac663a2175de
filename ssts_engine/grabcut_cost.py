"""The paper's GrabCut cost F'1 (section II.A), with measured shortcuts.

The projection seeds GrabCut through a trimap: its 7x7 erosion is sure foreground, the
projection probable foreground, a 24x24 dilation minus the projection probable background,
the rest sure background. F'1 is the harmonic mean of the IoU and the specificity between
the projection and GrabCut's output, counted only where the trimap is not sure background.

Kernel sizes are given in full-resolution pixels. On an image reduced by `scale` they
become `max(1, round(k * scale))` pixels, so the trimap covers the same part of the scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

Mask = NDArray[np.uint8]

SURE_FOREGROUND_KERNEL_PX = 7
PROBABLE_BACKGROUND_KERNEL_PX = 24


@dataclass(frozen=True)
class GrabCutSettings:
    """How the cost is computed. The defaults are the paper's: full frame, 5 iterations.

    `crop_margin_px` (full-resolution pixels) crops GrabCut to the probable region plus a
    margin; None runs it on the whole frame as the paper did.

    `rng_seed`: GrabCut starts its colour models (k-means++) from OpenCV's random
    generator, which is per thread and otherwise carries whatever last ran on that thread.
    Each call seeds it with this, so a frame's result depends on its inputs alone, not on
    the thread, the order or the number of workers.
    """

    iterations: int = 5
    crop_margin_px: int | None = None
    rng_seed: int = 0


def scaled_kernel(size_px: int, scale: float) -> int:
    return max(1, round(size_px * scale))


def trimap(projection: Mask, scale: float = 1.0) -> Mask:
    """GrabCut's four-class mask (cv2.GC_*) from a 0/1 projection."""
    fg = projection.astype(bool)
    k_fg = scaled_kernel(SURE_FOREGROUND_KERNEL_PX, scale)
    k_bg = scaled_kernel(PROBABLE_BACKGROUND_KERNEL_PX, scale)
    eroded = cv2.erode(projection, np.ones((k_fg, k_fg), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=0)
    dilated = cv2.dilate(projection, np.ones((k_bg, k_bg), np.uint8))
    out = np.full(projection.shape, cv2.GC_BGD, np.uint8)
    out[dilated.astype(bool)] = cv2.GC_PR_BGD
    out[fg] = cv2.GC_PR_FGD
    out[eroded.astype(bool)] = cv2.GC_FGD
    return out


def f1_prime(projection: Mask, segmentation: Mask, considered: NDArray[np.bool_]) -> float:
    """2 IoU SPC / (IoU + SPC) between projection and segmentation over `considered` pixels."""
    y = projection.astype(bool) & considered
    h = segmentation.astype(bool) & considered
    tp = np.count_nonzero(y & h)
    fp = np.count_nonzero(h & ~y)
    fn = np.count_nonzero(y & ~h)
    tn = np.count_nonzero(considered) - tp - fp - fn
    if tp == 0:
        return 0.0
    iou = tp / (tp + fp + fn)
    spc = tn / (tn + fp) if tn + fp > 0 else 0.0
    return 0.0 if iou + spc == 0 else 2.0 * iou * spc / (iou + spc)


@dataclass(frozen=True)
class FrameScore:
    score: float
    segmentation: Mask  # GrabCut's foreground, 0/1, same grid as the projection


def grabcut_score(
    image_bgr: NDArray[np.uint8],
    projection: Mask,
    settings: GrabCutSettings = GrabCutSettings(),
    scale: float = 1.0,
    view: NDArray[np.bool_] | None = None,
) -> FrameScore:
    """F'1 of one frame. `scale` is the image's size relative to full resolution; `view`
    (None: all of it) the pixels that show the scene: the projection is kept to it and only
    its pixels are counted, so a pose gains nothing by covering pixels that show nothing.

    An empty projection (or one entirely outside the image) scores 0, never NaN.
    """
    if view is not None:
        projection = np.where(view, projection, np.uint8(0)).astype(np.uint8)
    empty = np.zeros(projection.shape, np.uint8)
    if not projection.any():
        return FrameScore(0.0, empty)
    tri = trimap(projection, scale)
    y0, y1, x0, x1 = 0, tri.shape[0], 0, tri.shape[1]
    if settings.crop_margin_px is not None:
        ys, xs = np.nonzero(tri != cv2.GC_BGD)
        m = scaled_kernel(settings.crop_margin_px, scale)
        y0, y1 = max(0, ys.min() - m), min(tri.shape[0], ys.max() + 1 + m)
        x0, x1 = max(0, xs.min() - m), min(tri.shape[1], xs.max() + 1 + m)
    gc_mask = np.ascontiguousarray(tri[y0:y1, x0:x1])
    background = np.isin(gc_mask, (cv2.GC_BGD, cv2.GC_PR_BGD))
    if not background.any() or background.all():
        # GrabCut needs samples of both classes: a projection covering its whole window
        # says nothing about the tool.
        return FrameScore(0.0, empty)
    bgd_model = np.zeros((1, 65), np.float64)
    fgd_model = np.zeros((1, 65), np.float64)
    crop = np.ascontiguousarray(image_bgr[y0:y1, x0:x1])
    cv2.setRNGSeed(settings.rng_seed)  # the calling thread's generator only
    cv2.grabCut(crop, gc_mask, None, bgd_model, fgd_model, settings.iterations, cv2.GC_INIT_WITH_MASK)
    segmentation = empty.copy()
    segmentation[y0:y1, x0:x1] = np.isin(gc_mask, (cv2.GC_FGD, cv2.GC_PR_FGD))
    considered = tri != cv2.GC_BGD
    if view is not None:
        considered &= view
    return FrameScore(f1_prime(projection, segmentation, considered), segmentation)

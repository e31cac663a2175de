"""Label-free per-frame tool-likelihood maps, and the cheap pose score built on them.

A pose then costs a low-resolution render and a few masked means per frame, instead of a
GrabCut per frame: orders of magnitude more poses can be tried.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from ..render.raster import Tube, rasterize_tubes
from ..surgery import Camera

Array = NDArray[np.float64]
Map = NDArray[np.float32]
Image = NDArray[np.uint8]

_BINS = 16  # colour histogram bins per RGB channel


def greyness_map(image_rgb: Image) -> Map:
    """Prior tool likelihood in [0, 1]: instruments are grey metal, tissue is saturated.

    Chroma is measured in CIELAB relative to the frame's median chroma (the tissue's), so
    the map adapts to the scene's white balance; dark pixels carry no colour information
    and get a neutral 0.5.
    """
    lab = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2LAB).astype(np.float32)
    a = lab[..., 1] - 128.0
    b = lab[..., 2] - 128.0
    chroma = np.sqrt(a * a + b * b)
    reference = max(float(np.median(chroma)), 4.0)
    grey = np.clip(1.0 - chroma / reference, 0.0, 1.0)
    lightness = lab[..., 0] / 255.0
    weight = np.clip((lightness - 0.08) / 0.17, 0.0, 1.0)
    return (weight * grey + (1.0 - weight) * 0.5).astype(np.float32)


def colour_bins(image_rgb: Image) -> NDArray[np.int32]:
    """Index of each pixel's cell in a _BINS^3 RGB histogram."""
    q = (image_rgb.astype(np.int32) * _BINS) // 256
    return np.asarray((q[..., 0] * _BINS + q[..., 1]) * _BINS + q[..., 2], np.int32)


def colour_model(
    bins: Sequence[NDArray[np.int32]],
    foreground: Sequence[NDArray[np.bool_]],
    background: Sequence[NDArray[np.bool_]],
) -> NDArray[np.float32]:
    """Log-likelihood ratio per colour cell, pooled over frames, clipped to [-4, 4]."""
    n = _BINS**3
    fg = np.ones(n) * 0.5
    bg = np.ones(n) * 0.5
    for b, f, g in zip(bins, foreground, background, strict=True):
        fg += np.bincount(b[f], minlength=n)
        bg += np.bincount(b[g], minlength=n)
    llr = np.log(fg / fg.sum()) - np.log(bg / bg.sum())
    return np.clip(llr, -4.0, 4.0).astype(np.float32)


def likelihood_from_model(bins: NDArray[np.int32], llr: NDArray[np.float32]) -> Map:
    """Tool probability map in [0, 1] (logistic of the log-likelihood ratio)."""
    return (1.0 / (1.0 + np.exp(-llr[bins]))).astype(np.float32)


class MapScore:
    """Score of a pose: mean over frames of (mean map inside the projection - mean map in a
    ring around it). A frame whose projection is empty or outside the image scores 0."""

    def __init__(self, maps: Sequence[Map], camera: Camera, tubes: Sequence[Sequence[Tube]], ring_px: int):
        self.maps = list(maps)
        self.camera = camera
        self.tubes = [list(t) for t in tubes]
        k = 2 * max(1, ring_px) + 1
        self.kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        self.buffer = np.zeros((camera.height, camera.width), np.uint8)

    def frame_scores(self, T_cam_robot: Array) -> list[float]:
        out = []
        for m, tubes in zip(self.maps, self.tubes, strict=True):
            self.buffer.fill(0)
            silhouette = rasterize_tubes(tubes, self.camera, T_cam_robot, out=self.buffer)
            inside = cv2.countNonZero(silhouette)
            if inside == 0:
                out.append(0.0)
                continue
            ring = cv2.dilate(silhouette, self.kernel)
            ring -= silhouette
            if cv2.countNonZero(ring) == 0:
                out.append(0.0)
                continue
            out.append(cv2.mean(m, mask=silhouette)[0] - cv2.mean(m, mask=ring)[0])
        return out

    def __call__(self, T_cam_robot: Array) -> float:
        return float(np.mean(self.frame_scores(T_cam_robot)))

"""Projection and lens distortion.

The engine works on undistorted frames (the pinhole model of the paper) and maps every mask
it returns back onto the raw pixel grid of the uploaded frames, which is what a labelling
tool shows. Barrel distortion squeezes a wider field of view into the raw frame, so the
undistorted grid is padded until every raw pixel lands inside it: nothing at the raw
frame's border is lost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .surgery import Camera

Array = NDArray[np.float64]
RemapTable = tuple[NDArray[np.float32], NDArray[np.float32]]


def project_points(camera: Camera, p_cam: Array) -> Array:
    """Pinhole projection (no distortion) of camera-frame points (n, 3) -> pixels (n, 2)."""
    z = p_cam[:, 2]
    return np.stack(
        [camera.fx * p_cam[:, 0] / z + camera.cx, camera.fy * p_cam[:, 1] / z + camera.cy], axis=1
    )


@dataclass(frozen=True)
class LensMaps:
    """The undistorted (pinhole, padded) grid of a distorted camera and the remap tables
    between it and the raw grid.

    `undistorted` is the pinhole camera of the undistorted grid: same focal lengths, the
    principal point shifted by the padding. `raw_to_undistorted` (undistorted-grid sized)
    tells each undistorted pixel where to sample the raw frame; `undistorted_to_raw`
    (raw-grid sized) tells each raw pixel where it lies on the undistorted grid.
    """

    undistorted: Camera
    raw_to_undistorted: RemapTable
    undistorted_to_raw: RemapTable


def lens_maps(camera: Camera) -> LensMaps | None:
    """None when the camera has no distortion (both grids are the same)."""
    if not camera.has_distortion:
        return None
    K = camera.K
    D = np.array(camera.distortion, dtype=np.float64)
    xs, ys = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    raw = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
    und = cv2.undistortPoints(raw, K, D, P=K).reshape(camera.height, camera.width, 2)
    # Pad (symmetrically about the raw frame) until every raw pixel lands on the grid.
    pad_x = max(0, math.ceil(max(-und[..., 0].min(), und[..., 0].max() - (camera.width - 1)))) + 2
    pad_y = max(0, math.ceil(max(-und[..., 1].min(), und[..., 1].max() - (camera.height - 1)))) + 2
    grid = Camera(
        width=camera.width + 2 * pad_x,
        height=camera.height + 2 * pad_y,
        fx=camera.fx,
        fy=camera.fy,
        cx=camera.cx + pad_x,
        cy=camera.cy + pad_y,
    )
    map1, map2 = cv2.initUndistortRectifyMap(K, D, None, grid.K, (grid.width, grid.height), cv2.CV_32FC1)
    to_raw = ((und[..., 0] + pad_x).astype(np.float32), (und[..., 1] + pad_y).astype(np.float32))
    return LensMaps(undistorted=grid, raw_to_undistorted=(map1, map2), undistorted_to_raw=to_raw)


def working_camera(camera: Camera, maps: LensMaps | None) -> Camera:
    """The pinhole camera of the grid the engine works on."""
    return camera if maps is None else maps.undistorted


def undistort_frame(frame: NDArray[np.uint8], maps: LensMaps | None) -> NDArray[np.uint8]:
    """Raw frame -> undistorted frame on the padded pinhole grid (border pixels replicated
    where the padding sees beyond the raw frame)."""
    if maps is None:
        return frame
    m1, m2 = maps.raw_to_undistorted
    return cv2.remap(frame, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def mask_to_raw(mask: NDArray[np.uint8], maps: LensMaps | None) -> NDArray[np.uint8]:
    """A mask on the undistorted grid -> the same mask on the raw grid."""
    if maps is None:
        return mask
    m1, m2 = maps.undistorted_to_raw
    return cv2.remap(mask, m1, m2, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def mask_to_undistorted(mask: NDArray[np.uint8], maps: LensMaps | None) -> NDArray[np.uint8]:
    """A mask on the raw grid -> the undistorted grid (e.g. ground truth for evaluation)."""
    if maps is None:
        return mask
    m1, m2 = maps.raw_to_undistorted
    return cv2.remap(mask, m1, m2, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

"""Projection and lens distortion.

The engine works on undistorted frames (the pinhole model of the paper) and maps every mask
it returns back onto the raw pixel grid of the uploaded frames, which is what a labelling
tool shows.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .surgery import Camera

Array = NDArray[np.float64]


def project_points(camera: Camera, p_cam: Array) -> Array:
    """Pinhole projection (no distortion) of camera-frame points (n, 3) -> pixels (n, 2)."""
    z = p_cam[:, 2]
    return np.stack(
        [camera.fx * p_cam[:, 0] / z + camera.cx, camera.fy * p_cam[:, 1] / z + camera.cy], axis=1
    )


@dataclass(frozen=True)
class LensMaps:
    """Remap tables between the raw (distorted) grid and the undistorted grid, same size and K."""

    raw_to_undistorted: tuple[NDArray[np.float32], NDArray[np.float32]]
    undistorted_to_raw: tuple[NDArray[np.float32], NDArray[np.float32]]


def lens_maps(camera: Camera) -> LensMaps | None:
    """None when the camera has no distortion (both grids are the same)."""
    if not camera.has_distortion:
        return None
    K = camera.K
    D = np.array(camera.distortion, dtype=np.float64)
    size = (camera.width, camera.height)
    # For each undistorted pixel: where to sample the raw frame.
    map1, map2 = cv2.initUndistortRectifyMap(K, D, None, K, size, cv2.CV_32FC1)
    # For each raw pixel: where it lands in the undistorted image (used to sample masks).
    xs, ys = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    raw = np.stack([xs.ravel(), ys.ravel()], axis=1).reshape(-1, 1, 2)
    und = cv2.undistortPoints(raw, K, D, P=K).reshape(camera.height, camera.width, 2)
    inv1 = und[..., 0].astype(np.float32)
    inv2 = und[..., 1].astype(np.float32)
    return LensMaps(raw_to_undistorted=(map1, map2), undistorted_to_raw=(inv1, inv2))


def undistort_frame(frame: NDArray[np.uint8], maps: LensMaps | None) -> NDArray[np.uint8]:
    """Raw frame -> undistorted frame on the same grid."""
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

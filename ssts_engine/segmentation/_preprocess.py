"""Frames to network inputs and back: the one resizing both training and inference use."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import torch
from numpy.typing import NDArray

from ..errors import SstsError

Image = NDArray[np.uint8]


def check_frame(image: NDArray[np.generic], what: str) -> None:
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise SstsError(f"{what}: expected an RGB uint8 image of shape (H, W, 3), got {image.dtype} {image.shape}")
    if image.shape[0] < 1 or image.shape[1] < 1:
        raise SstsError(f"{what}: the image is empty, shape {image.shape}")


def resize_plane(plane: NDArray[np.float32], height: int, width: int) -> NDArray[np.float32]:
    """Area-average when shrinking (no aliasing), bilinear when growing."""
    if plane.shape[:2] == (height, width):
        return plane
    shrinking = height * width < plane.shape[0] * plane.shape[1]
    interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
    return np.asarray(cv2.resize(plane, (width, height), interpolation=interpolation), dtype=np.float32)


def images_to_tensor(images: Sequence[Image], size: int) -> torch.Tensor:
    """(N, 3, size, size) float32 RGB in 0..1 from uint8 (H, W, 3) frames of any size."""
    planes = [resize_plane(np.asarray(im, dtype=np.float32) / 255.0, size, size) for im in images]
    return torch.from_numpy(np.stack(planes)).permute(0, 3, 1, 2).contiguous()


def masks_to_tensor(masks: Sequence[NDArray[np.generic]], size: int) -> torch.Tensor:
    """(N, 1, size, size) float32 soft targets in 0..1 from 0/1 masks of any size."""
    planes = [resize_plane(np.asarray(m, dtype=np.float32), size, size) for m in masks]
    return torch.from_numpy(np.stack(planes))[:, None].contiguous()

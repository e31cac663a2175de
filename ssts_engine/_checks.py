"""Checks of the arrays that enter the segmentation functions, with messages that say how to fix them."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .errors import SstsError


def check_image(image_rgb: NDArray[Any], what: str = "image_rgb") -> None:
    if image_rgb.ndim != 3 or image_rgb.shape[2] != 3 or image_rgb.dtype != np.uint8:
        raise SstsError(
            f"{what}: expected an RGB uint8 image of shape (H, W, 3), got {image_rgb.dtype} {image_rgb.shape}"
        )


def check_same_grid(array: NDArray[Any], shape: tuple[int, ...], what: str, reference: str) -> None:
    if array.shape != shape:
        raise SstsError(
            f"{what}: expected shape {shape} (the {reference}'s height and width), got {array.shape}; "
            "resize it to the same pixel grid first"
        )


def check_binary_mask(mask: NDArray[Any], what: str) -> None:
    """A 2-D 0/1 mask of bool or integer dtype."""
    if mask.ndim != 2:
        raise SstsError(f"{what}: expected a 2-D mask (H, W), got shape {mask.shape}")
    if mask.dtype != np.bool_ and not np.issubdtype(mask.dtype, np.integer):
        raise SstsError(f"{what}: expected a bool or integer 0/1 mask, got dtype {mask.dtype}")
    if mask.size and (mask.min() < 0 or mask.max() > 1):
        raise SstsError(
            f"{what}: expected values 0 and 1, got values in [{mask.min()}, {mask.max()}]; "
            "for a 0/255 mask pass (mask > 0)"
        )


def check_probability(probability: NDArray[Any], what: str = "probability") -> None:
    """A 2-D floating map with finite values in [0, 1]."""
    if probability.ndim != 2:
        raise SstsError(f"{what}: expected a 2-D map (H, W), got shape {probability.shape}")
    if not np.issubdtype(probability.dtype, np.floating):
        raise SstsError(
            f"{what}: expected floating tool probabilities in [0, 1], got dtype {probability.dtype}; "
            "convert a 0/1 mask with mask.astype(np.float32)"
        )
    if probability.size and not (np.isfinite(probability).all() and probability.min() >= 0 and probability.max() <= 1):
        raise SstsError(
            f"{what}: expected finite values in [0, 1]; apply a sigmoid (or softmax) to the network's logits first"
        )


def check_scale(scale: float) -> None:
    if not 0 < scale <= 1:
        raise SstsError(f"scale must be in (0, 1] (1 is full resolution), got {scale}")


def reduced_size(shape: tuple[int, ...], scale: float) -> tuple[int, int]:
    """cv2's (width, height) of an (H, W, ...) grid reduced by `scale`, at least one pixel each."""
    return max(1, round(shape[1] * scale)), max(1, round(shape[0] * scale))


def shrink(array: NDArray[Any], size: tuple[int, int]) -> NDArray[Any]:
    """Area-average `array` down to cv2 `size`; a no-op when the size already matches."""
    if (array.shape[1], array.shape[0]) == size:
        return array
    return cv2.resize(array, size, interpolation=cv2.INTER_AREA)

"""In-place image arithmetic with OpenCV: numpy's broadcasting over three channels is several
times slower, and these run on every frame."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]


def rgb(r: F32, g: F32, b: F32) -> F32:
    return cv2.merge([r.astype(np.float32), g.astype(np.float32), b.astype(np.float32)])


def blend(dst: F32, src: F32, alpha: F32) -> None:
    """dst += (src - dst) * alpha, in place; `alpha` (h, w) is shared by the three channels."""
    diff = cv2.subtract(src, dst)
    a = alpha.astype(np.float32)
    cv2.multiply(diff, cv2.merge([a, a, a]), dst=diff)
    cv2.add(dst, diff, dst=dst)


def scale(dst: F32, factor: F32) -> None:
    """dst *= factor, in place; `factor` (h, w)."""
    f = factor.astype(np.float32)
    cv2.multiply(dst, cv2.merge([f, f, f]), dst=dst)


def shifted(a: F32, down: int, right: int) -> F32:
    """`a` moved down and right, zeros coming in (np.roll would wrap the far edge around)."""
    out = np.zeros_like(a)
    out[down:, right:] = a[: a.shape[0] - down, : a.shape[1] - right]
    return out

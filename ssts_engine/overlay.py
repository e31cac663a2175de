"""Pictures a person can check: masks drawn over frames."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]


def draw_overlay(
    image_rgb: Image,
    layers: Sequence[tuple[NDArray[np.uint8], tuple[int, int, int], str]],
    fill_alpha: float = 0.25,
) -> Image:
    """Draw each (mask, RGB colour, caption) as a tinted area with its outline, captions top-left."""
    out = image_rgb.copy()
    for k, (mask, colour, caption) in enumerate(layers):
        m = mask.astype(bool)
        if m.any():
            tint = np.array(colour, np.float32)
            out[m] = (out[m] * (1 - fill_alpha) + tint * fill_alpha).astype(np.uint8)
            contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(out, contours, -1, colour, 2, lineType=cv2.LINE_AA)
        # Captions on a dark band, so they stay legible on bright tissue.
        (w, h), base = cv2.getTextSize(caption, cv2.FONT_HERSHEY_SIMPLEX, 0.6, 1)
        y = 22 + 24 * k
        cv2.rectangle(out, (6, y - h - 5), (14 + w, y + base + 2), (0, 0, 0), thickness=-1)
        cv2.putText(out, caption, (10, y), cv2.FONT_HERSHEY_SIMPLEX, 0.6, colour, 1, cv2.LINE_AA)
    return out

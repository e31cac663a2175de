"""The part of the sensor the endoscope's optics light: the whole frame, an image circle, or
an octagonal mask (as many video processors crop), with a soft edge and black beyond it.

Shapes are in raw pixels, about a centre given as an offset from the frame's centre
(optics are not centred on the sensor to the pixel).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]
U8 = NDArray[np.uint8]
Array = NDArray[np.float64]

FovShape = Literal["frame", "circle", "octagon"]


@dataclass(frozen=True)
class FieldStop:
    """Where the generated frame shows the scene: the optics' field stop, soft edge and all (the
    engine's `field_of_view.FieldOfView` is what a surgery description gives or a calibration finds).

    circle: radius `radius_px`. octagon: |x| <= half_width, |y| <= half_height and
    |x| + |y| <= `radius_px` (the cut corners). `edge_px` is the width of the soft edge.
    """

    shape: FovShape
    width: int
    height: int
    centre_offset_px: tuple[float, float] = (0.0, 0.0)
    radius_px: float = 0.0
    half_size_px: tuple[float, float] = (0.0, 0.0)
    edge_px: float = 1.5

    @property
    def centre(self) -> tuple[float, float]:
        return (self.width - 1) / 2.0 + self.centre_offset_px[0], (self.height - 1) / 2.0 + self.centre_offset_px[1]

    def signed_distance(self, u: Array, v: Array) -> Array:
        """Distance (px) of pixels to the edge of what the frame shows (the shape within the
        frame): negative inside, positive outside."""
        frame: Array = np.maximum(
            np.maximum(-0.5 - u, u - (self.width - 0.5)), np.maximum(-0.5 - v, v - (self.height - 0.5))
        )
        return frame if self.shape == "frame" else np.maximum(self._stop_distance(u, v), frame)

    def _stop_distance(self, u: Array, v: Array) -> Array:
        """Signed distance (px) to the field stop's edge, ignoring the frame."""
        cx, cy = self.centre
        dx, dy = np.abs(u - cx), np.abs(v - cy)
        if self.shape == "circle":
            circle: Array = np.hypot(dx, dy) - self.radius_px
            return circle
        a, b = self.half_size_px
        diagonal = (dx + dy - self.radius_px) / math.sqrt(2.0)
        octagon: Array = np.maximum(np.maximum(dx - a, dy - b), diagonal)
        return octagon

    def transmission(self) -> F32:
        """(h, w) share of the light that reaches each pixel: 1 inside, 0 beyond, a smooth ramp
        `edge_px` wide across the edge (the blurred image of the field stop)."""
        if self.shape == "frame":
            return np.ones((self.height, self.width), np.float32)
        ys, xs = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        d = self._stop_distance(xs, ys)
        t = np.clip(0.5 - d / max(self.edge_px, 1e-6), 0.0, 1.0)
        return (t * t * (3.0 - 2.0 * t)).astype(np.float32)

    def mask(self) -> U8:
        """(h, w) 0/1: the pixels that show the scene (transmission at least one half)."""
        return (self.transmission() >= 0.5).astype(np.uint8)

    def halo(self, reach_px: float) -> F32:
        """(h, w) stray light beyond the edge, falling off over `reach_px` (lens flare)."""
        ys, xs = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        d = np.maximum(self._stop_distance(xs, ys), 0.0)
        outside = 1.0 - self.transmission()
        return (np.exp(-d / max(reach_px, 1e-6)) * outside).astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"shape": self.shape}
        if self.shape != "frame":
            out["centre_px"] = list(self.centre)
            out["radius_px"] = self.radius_px
            out["edge_px"] = self.edge_px
        if self.shape == "octagon":
            out["half_size_px"] = list(self.half_size_px)
        return out


def metering_weights(fov: FieldStop, scale: int) -> F32:
    """(h / scale, w / scale) weights of an auto-exposure's centre-weighted metering, inside
    the field of view only."""
    small = cv2.resize(fov.transmission(), (fov.width // scale, fov.height // scale), interpolation=cv2.INTER_AREA)
    h, w = small.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    cx, cy = fov.centre[0] / scale, fov.centre[1] / scale
    spread = 0.35 * max(h, w)
    centre = np.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / (2.0 * spread * spread))
    weights = (small * (0.3 + 0.7 * centre)).astype(np.float32)
    weights /= max(float(weights.sum()), 1e-9)
    return weights

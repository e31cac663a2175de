"""The endoscope between the scene and the file: lens distortion, vignetting, exposure,
motion blur and sensor noise.

The scene is drawn on an undistorted pinhole canvas. With lens distortion the canvas is
padded so that it covers every raw pixel (barrel distortion shows more than the
same-size pinhole grid), then warped onto the raw grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..camera import lens_maps
from ..surgery import Camera

F32 = NDArray[np.float32]
U8 = NDArray[np.uint8]


@dataclass(frozen=True)
class Canvas:
    """The pinhole grid the scene is drawn on, and how it maps onto the raw grid.

    `raw_to_canvas` gives, for each raw pixel, the canvas pixel it shows (None: the same).
    """

    camera: Camera
    raw: Camera
    raw_to_canvas: tuple[F32, F32] | None
    fixed_maps: tuple[NDArray[np.int16], NDArray[np.uint16]] | None = None  # the same, for speed

    def image_to_raw(self, image: F32) -> F32:
        if self.fixed_maps is None:
            return image
        m1, m2 = self.fixed_maps
        return cv2.remap(image, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    def mask_to_raw(self, mask: U8) -> U8:
        if self.raw_to_canvas is None:
            return mask
        mx, my = self.raw_to_canvas
        return cv2.remap(mask, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def make_canvas(raw: Camera) -> Canvas:
    """The engine's own padded undistorted grid (camera.lens_maps), so that the generator
    and the engine agree to the pixel on where the raw frame lies."""
    maps = lens_maps(raw)
    if maps is None:
        return Canvas(camera=raw, raw=raw, raw_to_canvas=None)
    mx, my = maps.undistorted_to_raw
    m1, m2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
    return Canvas(camera=maps.undistorted, raw=raw, raw_to_canvas=(mx, my), fixed_maps=(m1, m2))


def vignetting(
    raw: Camera,
    strength: float,
    width: float = 0.55,
    centre_px: tuple[float, float] = (0.0, 0.0),
    power: float = 1.0,
) -> F32:
    """(h, w, 3) light fall-off toward the image corners: cos^4 about the optical axis, and the
    light guides' cone of extent `width` (squared normalised radius), whose axis sits
    `centre_px` off the principal point; raised to `power`."""
    ys, xs = np.mgrid[0 : raw.height, 0 : raw.width].astype(np.float32)
    rx = (xs - np.float32(raw.cx)) / np.float32(raw.fx)
    ry = (ys - np.float32(raw.cy)) / np.float32(raw.fy)
    r2 = rx * rx + ry * ry
    cos4 = 1.0 / (1.0 + r2) ** 2
    if centre_px != (0.0, 0.0):
        lx = (xs - np.float32(raw.cx + centre_px[0])) / np.float32(raw.fx)
        ly = (ys - np.float32(raw.cy + centre_px[1])) / np.float32(raw.fy)
        cone = np.exp(-(lx * lx + ly * ly) / width)
    else:
        cone = np.exp(-r2 / width)
    v = (1.0 - strength) + strength * (0.45 * cos4 + 0.55 * cone) / 1.0
    if power != 1.0:
        v = v**power
    v = v.astype(np.float32)
    return cv2.merge([v, v, v])


# The tone curve saturates at linear 2; it is indexed by the square root of the light, which
# spends the 256 levels about as a gamma-2.2 output does.
_TONE_MAX = 2.0
_TONE_SCALE = 255.0 / math.sqrt(_TONE_MAX)


def _tone_curve() -> U8:
    """Linear light -> 8-bit: a soft shoulder (highlights saturate late), then gamma 1/2.2."""
    x = (np.arange(256, dtype=np.float64) / _TONE_SCALE) ** 2
    y = np.minimum(x * (1.0 + x / 4.0) / (1.0 + x), 1.0)
    return np.clip(np.power(y, 1.0 / 2.2) * 255.0 + 0.5, 0, 255).astype(np.uint8)


_TONE_LUT = _tone_curve()


def lifted_tone(black_level: float) -> U8:
    """The tone curve on a sensor whose black sits at `black_level` (8-bit levels)."""
    lut = black_level + _TONE_LUT.astype(np.float64) * (255.0 - black_level) / 255.0
    return np.clip(np.rint(lut), 0, 255).astype(np.uint8)


def tonemap(linear: F32, gain: float, lut: U8 | None = None) -> U8:
    """Linear light (h, w, 3) -> 8-bit RGB (through `lut`, default the plain tone curve)."""
    x = cv2.multiply(linear, (gain,) * 4)
    cv2.max(x, 0.0, dst=x)
    index = cv2.convertScaleAbs(cv2.sqrt(x), alpha=_TONE_SCALE)
    return cv2.LUT(index, _TONE_LUT if lut is None else lut)


def motion_blur(image: U8, length: float, angle: float) -> U8:
    size = max(3, math.ceil(length) | 1)
    kernel = np.zeros((size, size), np.float32)
    c = size // 2
    dx, dy = math.cos(angle) * length / 2, math.sin(angle) * length / 2
    cv2.line(kernel, (round(c - dx), round(c - dy)), (round(c + dx), round(c + dy)), 1.0, 1, cv2.LINE_AA)
    kernel /= kernel.sum()
    return cv2.filter2D(image, -1, kernel, borderType=cv2.BORDER_REFLECT)


class NoiseBank:
    """A few frames of sensor noise; each frame takes one at a random offset and flip."""

    _PAD = 24

    def __init__(self, rng: np.random.Generator, raw: Camera, sigma: float, count: int = 4) -> None:
        h, w = raw.height + self._PAD, raw.width + self._PAD
        self.shape = (raw.height, raw.width)
        bank = []
        for _ in range(count):
            luma = rng.standard_normal((h, w, 1), dtype=np.float32)
            chroma = rng.standard_normal((h, w, 3), dtype=np.float32)
            # Demosaicking correlates neighbouring pixels: a light blur, then renormalise.
            n = cv2.GaussianBlur(0.8 * luma + 0.6 * chroma, (0, 0), 0.6)
            n *= np.float32(sigma / max(float(n.std()), 1e-6))
            bank.append(np.clip(np.rint(n), -127, 127).astype(np.int16))
        self.bank = bank

    def apply(self, image: U8, rng: np.random.Generator, scale: float = 1.0) -> U8:
        """`image` plus one frame of noise, `scale` times the bank's (the camera's gain)."""
        n = self.bank[int(rng.integers(len(self.bank)))]
        oy, ox = (int(v) for v in rng.integers(0, self._PAD, 2))
        h, w = self.shape
        patch = n[oy : oy + h, ox : ox + w]
        if rng.random() < 0.5:
            patch = patch[:, ::-1]
        if scale != 1.0:
            patch = np.rint(patch * np.float32(scale)).astype(np.int16)
        out = image.astype(np.int16)
        out += patch
        return np.clip(out, 0, 255).astype(np.uint8)

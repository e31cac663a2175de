"""The field of view: the part of the raw frame that the endoscope's optics light.

Flexible and fibre scopes show a round or octagonal image inside black; a wide-angle lens's
corners can lie beyond its image circle; a video processor may black out a corner. Pixels
outside the field of view show nothing, so they take no part in any cost, map, judge or
training loss, and no label, mask or export covers them.

It is given in the surgery description (`camera.field_of_view`: a circle or a polygon in
raw pixels) or found from the frames without labels: pixels that stay dark in every frame,
whatever moves in front of the lens, are not in view (`detect_field_of_view`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

Image = NDArray[np.uint8]
BoolMask = NDArray[np.bool_]

FieldOfViewShape = Literal["circle", "polygon"]
FieldOfViewSource = Literal["given", "detected"]

MAX_POLYGON_POINTS = 256
# A frame where less than this share stays dark shows the scene everywhere.
_WHOLE_FRAME_SHARE = 0.995
# Detection needs the arms to have moved: one frame cannot tell dark tissue from no image.
MIN_DETECTION_FRAMES = 3
_DARK_BLUR_PX = 3.0
# Detection: a light blur (the frames' maximum already averages noise out), a threshold a
# tenth of the way from the black level to the scene (measured on generated optics: the
# detected mask then holds every pixel in view and a ring of at most ~2 px beyond it).
_DETECTION_BLUR_PX = 1.0
_DETECTION_STEP = 0.1
_DETECTION_MIN_STEP = 6.0
_DETECTION_CAP = 0.2
_EDGE_REACH_PX = 15
# cv2.fillPoly's fixed-point coordinates: 4 fractional bits, 1/16 px.
_SHIFT = 4


@dataclass(frozen=True)
class FieldOfView:
    """Where the raw frame shows the scene: a circle (`centre_px`, `radius_px`) or a polygon
    (`points_px`, in order), in raw pixels (pixel (0, 0) is centred at (0, 0)).

    `source` says whether the surgery description gave it or the frames showed it.
    """

    shape: FieldOfViewShape
    centre_px: tuple[float, float] = (0.0, 0.0)
    radius_px: float = 0.0
    points_px: tuple[tuple[float, float], ...] = ()
    source: FieldOfViewSource = "given"

    def mask(self, width: int, height: int) -> BoolMask:
        """(height, width) True at the pixels whose centre lies inside."""
        if self.shape == "circle":
            ys, xs = np.ogrid[0:height, 0:width]
            cx, cy = self.centre_px
            inside: BoolMask = (xs - cx) ** 2 + (ys - cy) ** 2 <= self.radius_px**2
            return inside
        canvas = np.zeros((height, width), np.uint8)
        points = np.rint(np.array(self.points_px) * (1 << _SHIFT)).astype(np.int32)
        cv2.fillPoly(canvas, [points], 1, lineType=cv2.LINE_8, shift=_SHIFT)
        filled: BoolMask = canvas.astype(bool)
        return filled

    def scaled(self, sx: float, sy: float) -> FieldOfView:
        """The same field of view on an image resized by (sx, sy), pixel centres preserved."""

        def point(x: float, y: float) -> tuple[float, float]:
            return (x + 0.5) * sx - 0.5, (y + 0.5) * sy - 0.5

        if self.shape == "circle":
            return replace(self, centre_px=point(*self.centre_px), radius_px=self.radius_px * 0.5 * (sx + sy))
        return replace(self, points_px=tuple(point(x, y) for x, y in self.points_px))

    def to_dict(self) -> dict[str, Any]:
        """The description's form (`source` added: the description's parser ignores it)."""
        if self.shape == "circle":
            return {"shape": "circle", "centre_px": list(self.centre_px), "radius_px": self.radius_px,
                    "source": self.source}
        return {"shape": "polygon", "points_px": [list(p) for p in self.points_px], "source": self.source}


def field_of_view_from_dict(doc: dict[str, Any]) -> FieldOfView:
    """The inverse of `FieldOfView.to_dict` for a document this engine wrote (a surgery
    description's is checked by `surgery.parse_surgery`)."""
    source: FieldOfViewSource = "detected" if doc.get("source") == "detected" else "given"
    if doc["shape"] == "circle":
        cx, cy = (float(v) for v in doc["centre_px"])
        return FieldOfView("circle", centre_px=(cx, cy), radius_px=float(doc["radius_px"]), source=source)
    points = tuple((float(x), float(y)) for x, y in doc["points_px"])
    return FieldOfView("polygon", points_px=points, source=source)


def recorded_view(calibration: Mapping[str, Any], image: Image) -> BoolMask | None:
    """The pixels of `image`'s grid inside the field of view that a calibration's facts
    record (calibration.json, a checkpoint's calibration); None: the whole frame."""
    fov = calibration.get("field_of_view")
    if not isinstance(fov, dict):
        return None
    height, width = image.shape[:2]
    return field_of_view_from_dict(fov).mask(width, height)


def dark_pixels(images_rgb: Sequence[Image], blur_px: float = _DARK_BLUR_PX) -> BoolMask:
    """Pixels that show nothing in any of the frames: an image circle's black border, a
    blacked-out corner. A pixel the arms cross is bright in some frame, or the scene behind
    it is; a border stays black whatever moves, so the brightest value a pixel takes over
    the frames (lightly blurred, against compression noise) tells them apart."""
    brightest = _brightest(images_rgb, blur_px)
    reference = max(float(np.percentile(brightest, 95)), 1.0)
    dark: BoolMask = brightest < max(12.0, 0.06 * reference)
    return dark


def _brightest(images_rgb: Sequence[Image], blur_px: float) -> NDArray[np.float32]:
    blurred = [
        cv2.GaussianBlur(cv2.cvtColor(im, cv2.COLOR_RGB2GRAY).astype(np.float32), (0, 0), blur_px)
        for im in images_rgb
    ]
    brightest: NDArray[np.float32] = np.max(np.stack(blurred), axis=0)
    return brightest


def _outside_pixels(images_rgb: Sequence[Image]) -> BoolMask:
    """The pixels beyond the field stop: dark in absolute terms (at most a tenth of the way
    from the black level to the scene's brightness; a dim, vignetted corner of the scene is
    not), or less than halfway from the black level to the brightest pixel near them (the
    soft edge's outer half and the stray light beyond it: the stop's edge is where half the
    light gets through)."""
    brightest = _brightest(images_rgb, _DETECTION_BLUR_PX)
    black = float(np.percentile(brightest, 1))
    reference = max(float(np.percentile(brightest, 95)), 1.0)
    threshold = min(black + _DETECTION_STEP * (reference - black), _DETECTION_CAP * reference)
    dark = (brightest < max(threshold, black + _DETECTION_MIN_STEP)) & (brightest < _DETECTION_CAP * reference)
    if not dark.any():
        return dark
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (_EDGE_REACH_PX, _EDGE_REACH_PX))
    nearby = cv2.dilate(brightest, kernel)
    near_dark = cv2.dilate(dark.astype(np.uint8), kernel).astype(bool)
    outside: BoolMask = dark | (near_dark & (brightest < black + 0.5 * (nearby - black)))
    return outside


def detect_field_of_view(images_rgb: Sequence[Image]) -> FieldOfView | None:
    """The field of view the frames show, as a polygon (the convex outline of the largest
    region that is bright in some frame); None when the whole frame shows the scene or
    there are fewer than `MIN_DETECTION_FRAMES` frames to tell."""
    if len(images_rgb) < MIN_DETECTION_FRAMES:
        return None
    dark = _outside_pixels(images_rgb)
    if np.mean(dark) <= 1.0 - _WHOLE_FRAME_SHARE:
        return None
    count, regions, stats, _ = cv2.connectedComponentsWithStats((~dark).astype(np.uint8), connectivity=8)
    if count < 2:
        return None
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    ys, xs = np.nonzero(regions == largest)
    # The outline of the pixels' squares, not of their centres: the hull then holds every pixel.
    corners = np.concatenate(
        [np.stack([xs + dx, ys + dy], axis=1) for dx in (-0.5, 0.5) for dy in (-0.5, 0.5)]
    ).astype(np.float32)
    hull = cv2.convexHull(corners)
    outline = cv2.approxPolyDP(hull, 0.75, True).reshape(-1, 2)
    if len(outline) > MAX_POLYGON_POINTS:
        outline = cv2.approxPolyDP(hull, 2.0, True).reshape(-1, 2)
    height, width = dark.shape
    found = FieldOfView("polygon", points_px=tuple((float(x), float(y)) for x, y in outline), source="detected")
    if np.mean(found.mask(width, height)) >= _WHOLE_FRAME_SHARE:
        return None
    return found

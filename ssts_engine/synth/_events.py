"""Events of a surgery that come and go: tissue flaps in front of the tool, smoke, motion blur.

Each is planned once (`plan_*`, from the generator's random stream) and drawn per frame from
its time window alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from ..geometry import transform_points
from ..kinematics import ArmJoints
from ..surgery import Arm, Camera
from ._motion import ArmMotion
from ._pixels import blend, rgb, scale, shifted
from ._spec import SynthSpec
from ._texture import TissueTexture, fbm
from ._tool import ShapeError, arm_sections, true_backbone

F32 = NDArray[np.float32]
U8 = NDArray[np.uint8]

SMOKE_SCALE = 4  # the smoke field is drawn at 1/SMOKE_SCALE of the canvas
_SMOKE_RGB = np.array([0.80, 0.78, 0.74], np.float32)


@dataclass(frozen=True)
class Window:
    """A time span (s) with raised-cosine ramps of `ramp` seconds at both ends."""

    start: float
    end: float
    ramp: float

    def weight(self, t: float) -> float:
        w = min((t - self.start) / self.ramp, (self.end - t) / self.ramp, 1.0)
        return 0.0 if w <= 0.0 else 0.5 - 0.5 * math.cos(math.pi * w)


@dataclass(frozen=True)
class Occluder:
    """A tissue flap in front of the tool, as a crop that grows from an anchor.

    The crop is on the canvas's grid but may reach beyond it (`x0`, `y0` below 0, or its far
    side past the canvas): a flap the frame cuts goes on outside it, so that while it grows
    toward its anchor the frame's edge does not show inside the image as a straight cut.
    """

    window: Window
    x0: int
    y0: int
    alpha: F32 = field(repr=False)
    inner: F32 = field(repr=False)  # distance from the flap's edge (px), for its curl shading
    anchor: tuple[float, float]
    brightness: float
    bend: F32 = field(repr=False)  # (h, w) shading across the flap: it is not flat


@dataclass(frozen=True)
class Blur:
    """Motion blur (the endoscope shaken) of up to `length` px along `angle` (rad)."""

    window: Window
    length: float
    angle: float


@dataclass(frozen=True)
class Smoke:
    """A smoke phase (cautery) of peak `density` (0..1)."""

    window: Window
    density: float


def draw_occluder(image: F32, occluded: U8, occ: Occluder, w: float, t: float, texture: TissueTexture) -> None:
    """Draw a flap grown to `w` (0..1) over the canvas image; mark what it hides."""
    h, wd = occ.alpha.shape
    y0, x0 = occ.y0, occ.x0
    # The part of the crop that lies on the canvas.
    top, left = max(0, -y0), max(0, -x0)
    bottom, right = min(h, image.shape[0] - y0), min(wd, image.shape[1] - x0)
    if bottom <= top or right <= left:
        return
    s = 0.15 + 0.85 * w
    ax, ay = occ.anchor
    M = np.array([[s, 0.0, (1 - s) * ax], [0.0, s, (1 - s) * ay]], np.float32)
    alpha = cv2.warpAffine(occ.alpha, M, (wd, h), flags=cv2.INTER_LINEAR)
    inner = cv2.warpAffine(occ.inner, M, (wd, h), flags=cv2.INTER_LINEAR)[top:bottom, left:right]
    bend = cv2.warpAffine(occ.bend, M, (wd, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    bend = bend[top:bottom, left:right]
    # Shadow of the flap on what lies behind it, toward the bottom right (lights above-left).
    shadow = cv2.GaussianBlur(shifted(alpha, 16, 11), (0, 0), 10.0)[top:bottom, left:right]
    alpha = alpha[top:bottom, left:right]
    y0, x0, h, wd = y0 + top, x0 + left, bottom - top, right - left
    region = image[y0 : y0 + h, x0 : x0 + wd]
    scale(region, 1.0 - 0.6 * shadow)
    # The flap is the same tissue seen from closer: a mirrored patch of the texture.
    tex = texture
    th, tw = tex.diffuse.shape[:2]
    m = tex.margin
    ys, xs = np.mgrid[y0 : y0 + h, x0 : x0 + wd].astype(np.float32)
    drift = 0.4 * t
    flap = cv2.remap(
        tex.diffuse,
        (tw - 1 - m - xs + drift).astype(np.float32),
        (th - 1 - m - ys).astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REFLECT,
    )
    # Its edge curls away from the light, and the flap bends: lit more on one side.
    curl = np.clip(inner / np.float32(30.0), 0.0, 1.0)
    scale(flap, np.float32(occ.brightness) * (0.3 + 0.7 * np.sqrt(curl)) * bend)
    blend(region, flap, alpha)
    occluded[y0 : y0 + h, x0 : x0 + wd] |= (alpha > 0.5).astype(np.uint8)


def draw_smoke(image: F32, phases: tuple[Smoke, ...], field: F32, glow: F32, t: float) -> None:
    """Veil the canvas image with smoke; `field` is low-resolution noise, `glow` how the
    endoscope's light falls on it (canvas)."""
    density = max((s.density * s.window.weight(t) for s in phases), default=0.0)
    if density < 0.01:
        return
    h, w = image.shape[:2]
    fh, fw = field.shape
    sh, sw = h // SMOKE_SCALE + 1, w // SMOKE_SCALE + 1
    # Smoke rises and swirls: two layers of the same field moving differently.
    oy = int((fh - sh) * (0.5 + 0.5 * math.sin(0.35 * t)))
    ox = int((fw - sw) * (0.5 + 0.5 * math.cos(0.21 * t)))
    oy2 = int((fh - sh) * (0.5 + 0.5 * math.cos(0.27 * t + 1.0)))
    low = 0.6 * field[oy : oy + sh, ox : ox + sw]
    low = low + 0.4 * field[oy2 : oy2 + sh, fw - sw - ox : fw - ox]
    alpha = np.clip(0.45 + 0.45 * low, 0.0, 1.0) * np.float32(density)
    alpha = cv2.resize(alpha, (w, h), interpolation=cv2.INTER_LINEAR)
    blend(image, rgb(glow * _SMOKE_RGB[0], glow * _SMOKE_RGB[1], glow * _SMOKE_RGB[2]), alpha)


def plan_windows(
    rng: np.random.Generator, count: int, duration: float, span: tuple[float, float], length_s: tuple[float, float]
) -> list[Window]:
    out = []
    for _ in range(count):
        length = min(float(rng.uniform(*length_s)), 0.5 * duration)
        start = float(rng.uniform(*span)) * duration - 0.5 * length
        out.append(Window(start=start, end=start + length, ramp=max(0.25 * length, 1e-3)))
    return out


def plan_occluders(
    rng: np.random.Generator,
    spec: SynthSpec,
    cam: Camera,
    T_cam_robot: NDArray[np.float64],
    arm: Arm,
    motion: ArmMotion,
    duration: float,
) -> tuple[Occluder, ...]:
    """Flaps placed where `arm` (truly) will be: partial ones over its distal or proximal
    part, complete ones over everything of it in view."""
    plans = [False] * spec.occlusions_partial + [True] * spec.occlusions_complete
    beyond = max(cam.width, cam.height) // 2  # how far past the frame a flap may go on
    # Beyond the frame a flap ends on an ellipse around it, well inside the canvas drawn on:
    # the canvas's straight edge would show, as the frame's did, while the flap grows.
    grid_y, grid_x = np.ogrid[0 : cam.height + 2 * beyond, 0 : cam.width + 2 * beyond]
    reach = beyond - 80
    around = ((grid_x - (beyond + cam.width / 2)) / (cam.width / 2 + reach)) ** 2 + (
        (grid_y - (beyond + cam.height / 2)) / (cam.height / 2 + reach)
    ) ** 2 <= 1.0
    out = []
    for complete in plans:
        span = (0.35, 0.9) if complete else (0.1, 0.95)
        length_s = (0.7, 1.4) if complete else (0.9, 2.0)
        window = plan_windows(rng, 1, duration, span, length_s)[0]
        distal = rng.random() < 0.65
        times = np.linspace(window.start + window.ramp, window.end - window.ramp, 5)
        body = np.zeros((cam.height, cam.width), np.uint8)
        wide = np.zeros((cam.height + 2 * beyond, cam.width + 2 * beyond), np.uint8)  # the frame and around it
        for t in times:
            q = motion.true(np.array([t]))[0]
            bend, plane = motion.shaft_bend(np.array([t]))[0]
            joints = ArmJoints(float(q[0]), float(q[1]), float(q[2]))
            e = motion.error
            shape = ShapeError(float(bend), float(plane), e.curvature_skew, e.length_scale)
            bb = true_backbone(arm, joints, shape)
            p = transform_points(T_cam_robot, bb.points)
            front = p[:, 2] > 1.0 + arm.radius_mm
            p, s = p[front], bb.s[front]
            if len(p) < 2:
                continue
            bend_start, _ = arm_sections(arm, joints, shape)
            if not complete:
                keep = s >= bend_start + 4.0 if distal else s <= bend_start + 2.0
                if keep.sum() < 2:
                    keep = np.ones(len(p), bool)
                p = p[keep]
            uv = np.stack([cam.fx * p[:, 0] / p[:, 2] + cam.cx, cam.fy * p[:, 1] / p[:, 2] + cam.cy], axis=1)
            uv = np.rint(np.clip(uv, -3000, 3000)).astype(np.int32)
            radius = np.minimum(cam.fx * arm.radius_mm / p[:, 2], 800.0)
            for k in range(len(p) - 1):
                thick = int(2 * max(radius[k], radius[k + 1]) + (40 if complete else 14))
                cv2.line(body, tuple(uv[k]), tuple(uv[k + 1]), 1, max(thick, 3))
                cv2.line(wide, tuple(uv[k] + beyond), tuple(uv[k + 1] + beyond), 1, max(thick, 3))
        if not body.any():
            continue
        wobble = fbm(rng, body.shape, 6.0, 2)
        # The flap's anchor is drawn from its part in the frame, and the draws are the same
        # whatever lies beyond it, so the generator's random stream does not depend on that.
        x0, y0, full = _flap_crop(body, wobble, complete)
        ys, xs = np.nonzero(full)
        k = int(rng.integers(len(xs)))
        angle = rng.uniform(0, 2 * np.pi)
        wide &= around
        wide_x0, wide_y0, crop = _flap_crop(wide, cv2.copyMakeBorder(wobble, *[beyond] * 4, cv2.BORDER_REFLECT_101),
                                            complete)
        wide_x0, wide_y0 = wide_x0 - beyond, wide_y0 - beyond
        inner = cv2.distanceTransform(crop, cv2.DIST_L2, 5)
        alpha = cv2.GaussianBlur(crop.astype(np.float32), (0, 0), 0.8)
        gy, gx = np.mgrid[0 : crop.shape[0], 0 : crop.shape[1]].astype(np.float32)
        ramp = (gx * math.cos(angle) + gy * math.sin(angle)) / np.float32(max(crop.shape))
        bend = (0.7 + 0.6 * (ramp - ramp.min())).astype(np.float32)
        out.append(
            Occluder(
                window=window,
                x0=wide_x0,
                y0=wide_y0,
                alpha=alpha,
                inner=inner,
                anchor=(float(xs[k] + x0 - wide_x0), float(ys[k] + y0 - wide_y0)),
                brightness=float(rng.uniform(1.2, 1.6)),
                bend=bend,
            )
        )
    return tuple(out)


def _flap_crop(body: U8, wobble: F32, complete: bool) -> tuple[int, int, U8]:
    """The flap over `body` (its wobbly margin around it), cropped with 30 px around it within
    `body`'s grid: the crop's origin there, and the crop."""
    outside = cv2.distanceTransform((body == 0).astype(np.uint8), cv2.DIST_L2, 5)
    margin = (22.0 if complete else 8.0) * np.maximum(1.0 + 0.5 * wobble, 0.2)
    full = ((outside < margin) | (body > 0)).astype(np.uint8)
    x, y, w, h = cv2.boundingRect(full)
    pad = 30
    x0, y0 = max(0, x - pad), max(0, y - pad)
    x1, y1 = min(body.shape[1], x + w + pad), min(body.shape[0], y + h + pad)
    return x0, y0, full[y0:y1, x0:x1]

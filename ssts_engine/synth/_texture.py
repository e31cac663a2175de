"""Tissue behind the tools: precomputed texture layers and the smooth motion that warps them.

Layers live in texture coordinates, the undistorted canvas plus a margin on each side so
that drift and breathing never sample outside. Each frame warps them with one remap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ._spec import SynthSpec

F32 = NDArray[np.float32]
Array = NDArray[np.float64]


@dataclass(frozen=True)
class TissueTexture:
    """Tissue layers, (h, w) = canvas + 2 * margin.

    `diffuse` (h, w, 3): linear RGB already lit (albedo, shading, light fall-off with depth).
    `surface` (h, w, 4): normal x, y, z and wetness (specular weight, broken up by roughness).
    `blood` (h, w, 2) or None: time (s) at which blood reaches the pixel, and its shading.
    """

    diffuse: F32
    surface: F32
    blood: F32 | None
    margin: int


def fbm(rng: np.random.Generator, shape: tuple[int, int], cells: float, octaves: int,
        persistence: float = 0.5) -> F32:
    """Multi-octave value noise, zero mean and unit standard deviation.

    `cells` is how many noise cells the largest octave has across the longer side.
    """
    h, w = shape
    total = np.zeros(shape, np.float32)
    amp = 1.0
    for o in range(octaves):
        n = cells * 2**o
        gw = max(2, math.ceil(n * w / max(h, w))) + 3
        gh = max(2, math.ceil(n * h / max(h, w))) + 3
        grid = rng.standard_normal((gh, gw)).astype(np.float32)
        up = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        total += np.float32(amp) * up
        amp *= persistence
    total -= total.mean()
    total /= max(float(total.std()), 1e-6)
    return total


def _smoothstep(x: F32, lo: float, hi: float) -> F32:
    u = np.clip((x - lo) / (hi - lo), 0.0, 1.0)
    return (u * u * (3.0 - 2.0 * u)).astype(np.float32)


def _mix(a: F32 | np.ndarray, b: F32 | np.ndarray, t: F32) -> F32:
    """Per-pixel blend of colours (h, w, 3) or (3,) by t (h, w)."""
    t3 = t[..., None]
    return (np.asarray(a, np.float32) * (1.0 - t3) + np.asarray(b, np.float32) * t3).astype(np.float32)


def _vessels(rng: np.random.Generator, shape: tuple[int, int], count: int,
             width: tuple[float, float], length: tuple[float, float], depth: int = 2) -> F32:
    """Random branching curves (0..1 opacity): vessels, or painted vessels on a phantom."""
    img = np.zeros(shape, np.uint8)
    h, w = shape

    def grow(p: Array, heading: float, thick: float, steps: int, level: int) -> None:
        turn = rng.normal(0.0, 0.02)
        for k in range(steps):
            turn = 0.85 * turn + rng.normal(0.0, 0.05)
            heading += turn
            q = p + 5.0 * np.array([math.cos(heading), math.sin(heading)])
            t = max(1, round(thick * (1.0 - 0.6 * k / steps)))
            cv2.line(img, (round(p[0]), round(p[1])), (round(q[0]), round(q[1])), 255, t, cv2.LINE_AA)
            p = q
            if level < depth and rng.random() < 0.025:
                grow(p.copy(), heading + rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.1),
                     0.6 * thick, steps // 2, level + 1)

    for _ in range(count):
        start = np.array([rng.uniform(0, w), rng.uniform(0, h)])
        grow(start, rng.uniform(0, 2 * np.pi), rng.uniform(*width),
             int(rng.uniform(*length) / 5.0), 0)
    out = img.astype(np.float32) / 255.0
    return cv2.GaussianBlur(out, (0, 0), 0.6 + 0.25 * width[0])


def _surface(height: F32, strength: float) -> tuple[F32, F32, F32]:
    """Unit normals of a height field seen from the camera (z toward the lens)."""
    gx = cv2.Sobel(height, cv2.CV_32F, 1, 0, ksize=3) * np.float32(strength / 8.0)
    gy = cv2.Sobel(height, cv2.CV_32F, 0, 1, ksize=3) * np.float32(strength / 8.0)
    inv = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
    return (-gx * inv).astype(np.float32), (-gy * inv).astype(np.float32), inv.astype(np.float32)


def _lit(albedo: F32, nx: F32, ny: F32, nz: F32, depth_mm: F32, ref_mm: float,
         height: F32) -> F32:
    """Lambert under the endoscope's lights (beside the lens), 1/z^2 fall-off, crease shadows."""
    light = np.array([0.12, -0.18, 1.0]) / math.sqrt(1 + 0.12**2 + 0.18**2)
    lambert = np.clip(nx * light[0] + ny * light[1] + nz * light[2], 0.0, 1.0)
    occlusion = np.clip(1.0 + 1.5 * (height - cv2.GaussianBlur(height, (0, 0), 9.0)), 0.55, 1.0)
    falloff = np.clip((ref_mm / depth_mm) ** 2, 0.0, 2.2)
    shade = (0.12 + 0.88 * lambert) * occlusion * falloff
    return (albedo * shade[..., None]).astype(np.float32)


def build_texture(rng: np.random.Generator, spec: SynthSpec, canvas: tuple[int, int],
                  centre: tuple[float, float], margin: int) -> TissueTexture:
    """The preset's tissue on a canvas (height, width) whose optical centre is `centre`."""
    shape = (canvas[0] + 2 * margin, canvas[1] + 2 * margin)
    c = (centre[0] + margin, centre[1] + margin)
    builders = {"phantom": _phantom, "colon": _colon, "invivo": _invivo}
    diffuse, height, wet, blood = builders[spec.tissue](rng, shape, c, spec)
    nx, ny, nz = _surface(height, 1.0)
    rough = np.clip(0.45 + 0.6 * fbm(rng, shape, 90.0, 2), 0.0, 1.0)
    surface = np.stack([nx, ny, nz, (wet * rough * rough).astype(np.float32)], axis=2)
    return TissueTexture(diffuse=diffuse, surface=surface, blood=blood, margin=margin)


_Layers = tuple[F32, F32, F32, F32 | None]


def _grid(shape: tuple[int, int], c: tuple[float, float]) -> tuple[F32, F32]:
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
    return xs - np.float32(c[0]), ys - np.float32(c[1])


def _phantom(rng: np.random.Generator, shape: tuple[int, int], c: tuple[float, float],
             spec: SynthSpec) -> _Layers:
    """Plastic digestive model: pale pink-orange, a white rim, grey patches, a dark opening."""
    h, w = shape
    dx, dy = _grid(shape, c)
    big = fbm(rng, shape, 2.5, 4)
    detail = fbm(rng, shape, 12.0, 3)
    albedo = _mix(np.array([0.80, 0.46, 0.36]), np.array([0.88, 0.62, 0.44]),
                  _smoothstep(big + 0.3 * detail, -1.2, 1.2))
    # Grey plastic where the paint wore off, as desaturated as the tool.
    grey = _smoothstep(fbm(rng, shape, 3.0, 4), 0.7, 1.3)
    albedo = _mix(albedo, np.array([0.50, 0.49, 0.48]) * (1.0 + 0.1 * detail[..., None]), grey)
    painted = _vessels(rng, shape, 10, (1.5, 3.0), (80.0, 260.0))
    albedo = _mix(albedo, np.array([0.62, 0.24, 0.22]), 0.45 * painted)
    # The rim of the model's opening: a white ridge along part of an ellipse.
    angle = rng.uniform(0, 2 * np.pi)
    ca, sa = math.cos(angle), math.sin(angle)
    ex = (dx * ca + dy * sa) - np.float32(rng.uniform(-0.2, 0.2) * w)
    ey = (-dx * sa + dy * ca) - np.float32(rng.uniform(0.35, 0.5) * h)
    rim_r = rng.uniform(0.45, 0.6) * h
    ell = np.sqrt((ex / 1.4) ** 2 + ey**2) - np.float32(rim_r) + 6.0 * detail
    rim_w = rng.uniform(10.0, 18.0)
    rim = np.exp(-((ell / rim_w) ** 2)).astype(np.float32)
    albedo = _mix(albedo, np.array([0.86, 0.86, 0.84]), np.clip(1.3 * rim, 0.0, 1.0))
    inside = _smoothstep(-ell, 0.5 * rim_w, 2.5 * rim_w)  # beyond the rim: the model's far side
    height = (6.0 * big + 1.0 * detail + 4.0 * rim).astype(np.float32)
    depth = (48.0 + 8.0 * big + 70.0 * inside).astype(np.float32)
    diffuse = _lit(albedo, *_surface(height, 1.0), depth, 44.0, height)
    wet = (0.55 + 0.45 * rim).astype(np.float32)
    return diffuse, height, wet, None


def _colon(rng: np.random.Generator, shape: tuple[int, int], c: tuple[float, float],
           spec: SynthSpec) -> _Layers:
    """Silicone colon: pink wall, haustral folds around a dark lumen."""
    h, w = shape
    dx, dy = _grid(shape, c)
    lumen = (rng.uniform(-0.18, 0.18) * w, rng.uniform(-0.15, 0.1) * h)
    angle = rng.uniform(0, np.pi)
    ca, sa = math.cos(angle), math.sin(angle)
    ux, uy = dx - np.float32(lumen[0]), dy - np.float32(lumen[1])
    a = ux * ca + uy * sa
    b = (-ux * sa + uy * ca) * np.float32(rng.uniform(1.0, 1.3))
    warp = fbm(rng, shape, 3.0, 3)
    rho = (np.sqrt(a * a + b * b) / np.float32(0.62 * max(h, w)) * (1.0 + 0.08 * warp)).astype(np.float32)
    theta = np.arctan2(b, a)
    height = np.zeros(shape, np.float32)
    r = rng.uniform(0.1, 0.14)
    while r < 1.4:
        # Folds are partial rings whose height varies around the lumen.
        phase = rng.uniform(0, 2 * np.pi)
        along = 0.55 + 0.45 * np.sin(theta * rng.integers(1, 3) + phase).astype(np.float32)
        width = 0.10 * r
        height += np.float32(14.0 * r) * along * np.exp(-(((rho - r) / width) ** 2)).astype(np.float32)
        r *= rng.uniform(1.3, 1.5)
    detail = fbm(rng, shape, 14.0, 3)
    height += 0.6 * detail
    albedo = _mix(np.array([0.86, 0.45, 0.44]), np.array([0.80, 0.36, 0.40]),
                  _smoothstep(fbm(rng, shape, 4.0, 4), -1.5, 1.5))
    painted = _vessels(rng, shape, 14, (1.0, 2.5), (60.0, 200.0))
    albedo = _mix(albedo, np.array([0.58, 0.18, 0.24]), 0.4 * painted)
    depth = np.clip(19.0 / (rho + 0.07), 16.0, 400.0).astype(np.float32)
    nx, ny, nz = _surface(height, 1.0)
    # The wall runs along the view: it faces the lens more the nearer it is.
    wall = np.clip(0.25 + 0.9 * rho, 0.25, 1.0).astype(np.float32)
    diffuse = _lit(albedo, nx, ny, nz * wall, depth, 30.0, height)
    wet = np.full(shape, 0.85, np.float32)
    return diffuse, height, wet, None


def _invivo(rng: np.random.Generator, shape: tuple[int, int], c: tuple[float, float],
            spec: SynthSpec) -> _Layers:
    """Porcine mucosa: deep red, vessels, fat, pale dissected patches, blood that spreads."""
    h, w = shape
    dx, dy = _grid(shape, c)
    big = fbm(rng, shape, 2.5, 4)
    mid = fbm(rng, shape, 8.0, 3)
    albedo = _mix(np.array([0.50, 0.08, 0.07]), np.array([0.72, 0.24, 0.20]),
                  _smoothstep(big + 0.5 * mid, -1.5, 1.5))
    fat = _smoothstep(fbm(rng, shape, 4.0, 4), 1.0, 1.6)
    albedo = _mix(albedo, np.array([0.78, 0.58, 0.34]), 0.8 * fat)
    # Dissected submucosa: pale, nearly grey pink.
    pale = _smoothstep(fbm(rng, shape, 3.0, 4), 1.1, 1.6)
    albedo = _mix(albedo, np.array([0.70, 0.55, 0.52]), 0.85 * pale)
    deep = _vessels(rng, shape, 14, (5.0, 10.0), (150.0, 450.0))
    deep = cv2.GaussianBlur(deep, (0, 0), 3.0)
    albedo = _mix(albedo, np.array([0.26, 0.05, 0.12]), np.clip(0.8 * deep, 0, 1))
    small = _vessels(rng, shape, 50, (1.0, 3.0), (40.0, 180.0))
    albedo = _mix(albedo, np.array([0.36, 0.03, 0.04]), np.clip(0.9 * small, 0, 1))
    ridges = np.abs(fbm(rng, shape, 6.0, 4)).astype(np.float32)
    height = (5.0 * big + 3.0 * (1.0 - ridges) + 0.5 * mid).astype(np.float32)
    depth = (38.0 + 7.0 * big - 0.025 * dy).astype(np.float32)
    diffuse = _lit(albedo, *_surface(height, 1.0), depth, 40.0, height)
    wet = np.clip(0.7 + 0.3 * mid, 0.2, 1.0).astype(np.float32)
    blood = None
    if spec.blood:
        duration = spec.frame_count / spec.fps
        t_appear = np.full(shape, np.inf, np.float32)
        for _ in range(int(rng.integers(2, 4))):
            sx, sy = rng.uniform(0.2, 0.8) * w, rng.uniform(0.35, 0.85) * h
            t0 = rng.uniform(0.3, 0.8) * duration
            speed = rng.uniform(25.0, 60.0)  # px/s
            dist = np.sqrt((dx + np.float32(c[0] - sx)) ** 2 + (dy + np.float32(c[1] - sy)) ** 2)
            reach = dist * (1.0 + 0.5 * mid) / np.float32(speed)
            limit = rng.uniform(0.6, 1.2) * 90.0 / speed  # pools stop spreading
            t_src = np.where(reach < limit, t0 + reach, np.inf).astype(np.float32)
            t_appear = np.minimum(t_appear, t_src)
        shade = np.clip(0.5 + 0.5 * _surface(height, 1.0)[2], 0.0, 1.0)
        shade = shade * np.clip((40.0 / depth) ** 2, 0.0, 2.0)
        blood = np.stack([t_appear, shade.astype(np.float32)], axis=2)
    return diffuse, height, wet, blood


class TissueMotion:
    """Smooth displacement of the tissue in the canvas: drift, breathing and manual pushes.

    Built on a coarse grid and resized, so a frame's maps cost one resize and one add.
    """

    _CELL = 24

    def __init__(self, rng: np.random.Generator, spec: SynthSpec, canvas: tuple[int, int],
                 margin: int) -> None:
        h, w = canvas
        self.canvas = canvas
        self.margin = margin
        gh, gw = h // self._CELL + 2, w // self._CELL + 2
        duration = spec.frame_count / spec.fps
        self._drift = [(spec.drift_px / 3.0 * rng.uniform(0.5, 1.0),
                        rng.uniform(0.03, 0.15), rng.uniform(0, 2 * np.pi)) for _ in range(6)]
        # Breathing swells the tissue about a point and shifts it a little, not rigidly.
        ys, xs = np.mgrid[0:gh, 0:gw].astype(np.float32)
        cx, cy = rng.uniform(0.3, 0.7) * gw, rng.uniform(0.3, 0.7) * gh
        ex, ey = (xs - cx) / gw, (ys - cy) / gh
        swell = np.stack([ex, ey], axis=2) * 1.4
        wobble = np.stack([fbm(rng, (gh, gw), 2.0, 2), fbm(rng, (gh, gw), 2.0, 2)], axis=2) * 0.4
        self._breath_field = (swell + wobble + np.array([0.3, 0.8], np.float32)).astype(np.float32)
        self._breath = (spec.breathing_px, spec.breathing_hz, rng.uniform(0, 2 * np.pi))
        self._pushes = []
        for _ in range(spec.pushes):
            field = np.stack([fbm(rng, (gh, gw), 1.5, 2), fbm(rng, (gh, gw), 1.5, 2)], axis=2)
            field /= max(float(np.abs(field).max()), 1e-6)
            centre = rng.uniform(0.1, 0.95) * duration
            self._pushes.append((field.astype(np.float32) * np.float32(rng.uniform(8.0, 20.0)),
                                 centre, rng.uniform(0.8, 2.0)))
        self._gshape = (gh, gw)
        base_y, base_x = np.mgrid[0:h, 0:w].astype(np.float32)
        self._base = (base_x + np.float32(margin), base_y + np.float32(margin))

    @staticmethod
    def bound(spec: SynthSpec) -> int:
        """Margin (px) that no displacement exceeds."""
        return math.ceil(spec.drift_px * 1.05 + spec.breathing_px * 2.5 + 20.0 * 1.0 + 12.0)

    def breathing_phase(self, t: float) -> float:
        amp, hz, phase = self._breath
        return math.sin(2 * math.pi * hz * t + phase) + 0.25 * math.sin(4 * math.pi * hz * t + 2 * phase)

    def maps(self, t: float) -> tuple[F32, F32]:
        """cv2.remap maps: where each canvas pixel samples the texture at time t."""
        disp = np.zeros((*self._gshape, 2), np.float32)
        for k, (amp, hz, phase) in enumerate(self._drift):
            disp[..., k % 2] += np.float32(amp * math.sin(2 * math.pi * hz * t + phase))
        amp = self._breath[0]
        if amp > 0:
            disp += self._breath_field * np.float32(amp / 1.25 * self.breathing_phase(t) / 1.25)
        for field, centre, width in self._pushes:
            u = (t - centre) / width
            if abs(u) < 1.0:
                disp += field * np.float32(math.cos(0.5 * math.pi * u) ** 2)
        lim = np.float32(self.margin - 1)
        np.clip(disp, -lim, lim, out=disp)
        h, w = self.canvas
        full = cv2.resize(disp, (w, h), interpolation=cv2.INTER_LINEAR)
        return self._base[0] + full[..., 0], self._base[1] + full[..., 1]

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

_NEVER = 1e6  # seconds: blood that never comes


@dataclass(frozen=True)
class TissueTexture:
    """Tissue layers, (h, w) = canvas + 2 * margin.

    `diffuse` (h, w, 3): linear RGB already lit (albedo, shading, light fall-off with depth).
    `surface` (h, w, 4): normal x, y, z and wetness (specular weight, broken up by roughness).
    `blood` (h, w, 3) or None: time (s) at which blood reaches the pixel, its thickness
    there and its shading.
    """

    diffuse: F32
    surface: F32
    blood: F32 | None
    margin: int


def fbm(rng: np.random.Generator, shape: tuple[int, int], cells: float, octaves: int, persistence: float = 0.5) -> F32:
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


def _ridges(noise: F32, width: float) -> F32:
    """Smooth crests along the zero lines of a noise field (folds, mucosal ridges)."""
    return np.exp(-((noise / np.float32(width)) ** 2)).astype(np.float32)


def _mix(a: F32 | np.ndarray, b: F32 | np.ndarray, t: F32) -> F32:
    """Per-pixel blend of colours (h, w, 3) or (3,) by t (h, w)."""
    t3 = t[..., None]
    return (np.asarray(a, np.float32) * (1.0 - t3) + np.asarray(b, np.float32) * t3).astype(np.float32)


def _vessels(
    rng: np.random.Generator,
    shape: tuple[int, int],
    count: int,
    width: tuple[float, float],
    length: tuple[float, float],
    depth: int = 2,
) -> F32:
    """Random branching curves (0..1 opacity): vessels, or painted vessels on a phantom."""
    img = np.zeros(shape, np.uint8)
    h, w = shape

    def grow(p: Array, heading: float, thick: float, steps: int, level: int) -> None:
        turn = rng.normal(0.0, 0.02)
        for k in range(steps):
            turn = 0.8 * turn + rng.normal(0.0, 0.035)
            heading += turn
            q = p + 5.0 * np.array([math.cos(heading), math.sin(heading)])
            t = max(1, round(thick * (1.0 - 0.6 * k / steps)))
            cv2.line(img, (round(p[0]), round(p[1])), (round(q[0]), round(q[1])), 255, t, cv2.LINE_AA)
            p = q
            if level < depth and rng.random() < 0.025:
                grow(
                    p.copy(),
                    heading + rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.1),
                    0.6 * thick,
                    steps // 2,
                    level + 1,
                )

    for _ in range(count):
        start = np.array([rng.uniform(0, w), rng.uniform(0, h)])
        grow(start, rng.uniform(0, 2 * np.pi), rng.uniform(*width), int(rng.uniform(*length) / 5.0), 0)
    out = img.astype(np.float32) / 255.0
    return cv2.GaussianBlur(out, (0, 0), 0.6 + 0.25 * width[0])


def _surface(height: F32, slope: tuple[F32, F32]) -> tuple[F32, F32, F32]:
    """Unit normals (x, y, z toward the lens) of a height field (mm per px) on a tilted surface.

    `slope` is the tissue's own large-scale tilt (dz/dx, dz/dy): wet highlights need the
    local relief to turn a facet back toward the lens, so they stay sparse.
    """
    gx = cv2.Sobel(height, cv2.CV_32F, 1, 0, ksize=3) * np.float32(1.0 / 8.0) + slope[0]
    gy = cv2.Sobel(height, cv2.CV_32F, 0, 1, ksize=3) * np.float32(1.0 / 8.0) + slope[1]
    inv = 1.0 / np.sqrt(1.0 + gx * gx + gy * gy)
    return (-gx * inv).astype(np.float32), (-gy * inv).astype(np.float32), inv.astype(np.float32)


def _view(shape: tuple[int, int], c: tuple[float, float], f: float) -> tuple[F32, F32, F32]:
    """Unit vectors toward the lens, per texture pixel (where it starts, before any drift)."""
    dx, dy = _grid(shape, c)
    x, y = dx / np.float32(f), dy / np.float32(f)
    inv = 1.0 / np.sqrt(1.0 + x * x + y * y)
    return (-x * inv).astype(np.float32), (-y * inv).astype(np.float32), inv.astype(np.float32)


def _tilt(rng: np.random.Generator, shape: tuple[int, int], degrees: float) -> tuple[F32, F32]:
    """A smoothly varying tilt of about `degrees`, in a direction that wanders slowly."""
    angle = np.float32(rng.uniform(0, 2 * np.pi)) + 1.2 * fbm(rng, shape, 1.5, 2)
    mag = np.float32(math.tan(math.radians(degrees))) * (1.0 + 0.35 * fbm(rng, shape, 2.0, 2))
    return (mag * np.cos(angle)).astype(np.float32), (mag * np.sin(angle)).astype(np.float32)


def _lit(
    albedo: F32, normal: tuple[F32, F32, F32], view: tuple[F32, F32, F32], depth_mm: F32, ref_mm: float, crease: F32
) -> F32:
    """Lambert under the endoscope's lights (at the lens), 1/z^2 fall-off, crease shadows."""
    lambert = np.clip(normal[0] * view[0] + normal[1] * view[1] + normal[2] * view[2], 0.0, 1.0)
    occlusion = np.clip(1.0 + (crease - cv2.GaussianBlur(crease, (0, 0), 12.0)), 0.6, 1.0)
    falloff = np.clip((ref_mm / depth_mm) ** 2, 0.0, 2.2)
    shade = (0.15 + 0.85 * lambert) * occlusion * falloff
    return (albedo * shade[..., None]).astype(np.float32)


def build_texture(
    rng: np.random.Generator, spec: SynthSpec, canvas: tuple[int, int], centre: tuple[float, float], margin: int
) -> TissueTexture:
    """The preset's tissue on a canvas (height, width) whose optical centre is `centre`."""
    shape = (canvas[0] + 2 * margin, canvas[1] + 2 * margin)
    c = (centre[0] + margin, centre[1] + margin)
    view = _view(shape, c, 0.5 * (spec.fx + spec.fy))
    builders = {"phantom": _phantom, "colon": _colon, "invivo": _invivo}
    layers = builders[spec.tissue](rng, shape, c, spec)
    normal = _surface(layers.height, layers.slope)
    diffuse = _lit(layers.albedo, normal, view, layers.depth, layers.ref_mm, layers.crease)
    surface = np.stack([*normal, layers.wet], axis=2)
    blood = None if layers.blood is None else _flush(layers.blood)
    return TissueTexture(diffuse=_flush(diffuse), surface=_flush(surface), blood=blood, margin=margin)


def _flush(a: F32) -> F32:
    """Zero the denormal floats that exp() leaves: they slow every later operation tenfold."""
    return np.where(np.abs(a) < 1e-30, np.float32(0.0), a).astype(np.float32)


@dataclass(frozen=True)
class _Layers:
    albedo: F32
    height: F32  # relief, mm per pixel of slope scale
    slope: tuple[F32, F32]
    depth: F32  # mm from the lens
    ref_mm: float  # depth that the exposure is set for
    crease: F32  # large-scale relief whose hollows get darker
    wet: F32
    blood: F32 | None = None


def _grid(shape: tuple[int, int], c: tuple[float, float]) -> tuple[F32, F32]:
    ys, xs = np.mgrid[0 : shape[0], 0 : shape[1]].astype(np.float32)
    return xs - np.float32(c[0]), ys - np.float32(c[1])


def _gloss(rng: np.random.Generator, shape: tuple[int, int], base: float, patchy: float) -> F32:
    """Wetness: glossy and matte areas, so highlights come in clusters, not everywhere."""
    g = fbm(rng, shape, 6.0, 3)
    return np.clip(base + patchy * g, 0.0, 1.0).astype(np.float32)


def _phantom(rng: np.random.Generator, shape: tuple[int, int], c: tuple[float, float], spec: SynthSpec) -> _Layers:
    """Plastic digestive model: pale pink-orange, a white rim, grey patches, a dark opening."""
    h, w = shape
    dx, dy = _grid(shape, c)
    big = fbm(rng, shape, 2.0, 3)
    folds = _ridges(fbm(rng, shape, 3.0, 2), 0.35) * _smoothstep(fbm(rng, shape, 2.0, 2), -1.2, 1.0)
    grain = fbm(rng, shape, 40.0, 1)
    tone = _smoothstep(fbm(rng, shape, 3.0, 2), -2.0, 2.0)
    albedo = _mix(np.array([0.78, 0.42, 0.33]), np.array([0.90, 0.64, 0.46]), tone)
    blush = _smoothstep(fbm(rng, shape, 4.0, 2), 0.3, 1.6)
    albedo = _mix(albedo, np.array([0.70, 0.28, 0.24]), 0.5 * blush)
    # Grey plastic where the paint wore off, as desaturated as the tool.
    grey = _smoothstep(fbm(rng, shape, 2.5, 3), 0.8, 1.3)
    grey_tone = 0.52 + 0.12 * _smoothstep(fbm(rng, shape, 3.0, 2), -1.0, 1.0)
    albedo = _mix(albedo, grey_tone[..., None] * np.array([1.0, 0.98, 0.96]), grey)
    painted = _vessels(rng, shape, 8, (2.5, 4.5), (120.0, 320.0))
    albedo = _mix(albedo, np.array([0.58, 0.20, 0.20]), 0.5 * painted)
    albedo *= (1.0 + 0.03 * grain)[..., None]
    # The rim of the model's opening: a white ridge along part of an ellipse.
    angle = rng.uniform(0, 2 * np.pi)
    ca, sa = math.cos(angle), math.sin(angle)
    ex = (dx * ca + dy * sa) - np.float32(rng.uniform(-0.2, 0.2) * w)
    ey = (-dx * sa + dy * ca) - np.float32(rng.uniform(0.35, 0.5) * h)
    rim_r = rng.uniform(0.45, 0.6) * h
    ell = np.sqrt((ex / 1.4) ** 2 + ey**2) - np.float32(rim_r) + 5.0 * fbm(rng, shape, 6.0, 2)
    rim_w = rng.uniform(10.0, 16.0)
    rim = np.exp(-((ell / rim_w) ** 2)).astype(np.float32)
    albedo = _mix(albedo, np.array([0.85, 0.85, 0.83]), np.clip(1.4 * rim, 0.0, 1.0))
    inside = _smoothstep(-ell, 0.8 * rim_w, 4.0 * rim_w)  # beyond the rim: the model's far side
    height = (25.0 * big + 8.0 * folds + 0.3 * grain + 14.0 * rim).astype(np.float32)
    depth = (46.0 + 8.0 * big + 30.0 * inside).astype(np.float32)
    return _Layers(
        albedo=albedo,
        height=height,
        slope=_tilt(rng, shape, 22.0),
        depth=depth,
        ref_mm=52.0,
        crease=(3.0 * folds).astype(np.float32),
        wet=np.maximum(_gloss(rng, shape, 0.7, 0.2), rim),
    )


def _colon(rng: np.random.Generator, shape: tuple[int, int], c: tuple[float, float], spec: SynthSpec) -> _Layers:
    """Silicone colon: pink wall, haustral folds around a dark lumen."""
    h, w = shape
    dx, dy = _grid(shape, c)
    lumen = (rng.uniform(-0.18, 0.18) * w, rng.uniform(-0.15, 0.1) * h)
    angle = rng.uniform(0, np.pi)
    ca, sa = math.cos(angle), math.sin(angle)
    ux, uy = dx - np.float32(lumen[0]), dy - np.float32(lumen[1])
    stretch = np.float32(rng.uniform(1.0, 1.3))
    a = ux * ca + uy * sa
    b = (-ux * sa + uy * ca) * stretch
    scale = np.float32(0.62 * max(h, w))
    rho = (np.sqrt(a * a + b * b) / scale * (1.0 + 0.08 * fbm(rng, shape, 3.0, 3))).astype(np.float32)
    theta = np.arctan2(b, a)
    folds = np.zeros(shape, np.float32)
    r = rng.uniform(0.1, 0.14)
    while r < 1.4:
        # Folds are partial rings whose height varies around the lumen; sharp on the near side.
        phase = rng.uniform(0, 2 * np.pi)
        along = np.clip(0.5 + 0.7 * np.sin(theta * int(rng.integers(1, 3)) + phase), 0.0, 1.0)
        width = 0.09 * r
        u = (rho - np.float32(r)) / np.float32(width)
        profile = np.where(u < 0, np.exp(-(u * u) * 2.5), np.exp(-(u * u) * 0.6)).astype(np.float32)
        folds += along.astype(np.float32) * profile
        r *= rng.uniform(1.3, 1.5)
    detail = fbm(rng, shape, 14.0, 2)
    height = (18.0 * folds + 0.6 * detail).astype(np.float32)
    albedo = _mix(
        np.array([0.86, 0.45, 0.44]), np.array([0.78, 0.34, 0.38]), _smoothstep(fbm(rng, shape, 4.0, 2), -1.8, 1.8)
    )
    painted = _vessels(rng, shape, 16, (1.5, 3.0), (60.0, 200.0))
    albedo = _mix(albedo, np.array([0.60, 0.20, 0.26]), 0.35 * painted)
    depth = np.clip(19.0 / (rho + 0.07), 16.0, 400.0).astype(np.float32)
    # The wall runs along the view and leans away from the lumen: steeper close to it.
    lean = np.float32(1.0) / np.maximum(rho, np.float32(0.12)) * np.float32(0.35)
    rx, ry = ux / np.maximum(rho * scale, 1.0), uy / np.maximum(rho * scale, 1.0)
    slope = ((-lean * rx).astype(np.float32), (-lean * ry).astype(np.float32))
    wet = _gloss(rng, shape, 0.8, 0.25)
    if spec.stain > 0.0:
        albedo = _stained(rng, shape, albedo, folds, spec.stain)
    return _Layers(
        albedo=albedo,
        height=height,
        slope=slope,
        depth=depth,
        ref_mm=30.0,
        crease=(10.0 * folds).astype(np.float32),
        wet=wet,
    )


# Indigo carmine: a thin blue film on the mucosa, dark navy where it pools.
_DYE_FILM_RGB = np.array([0.30, 0.36, 0.58], np.float32)
_DYE_POOL_RGB = np.array([0.07, 0.10, 0.28], np.float32)


def _stained(rng: np.random.Generator, shape: tuple[int, int], albedo: F32, folds: F32, strength: float) -> F32:
    """Chromoendoscopy: sprayed dye tints the mucosa in patches where more of it landed and
    pools, dark, in the fine grooves and below the folds."""
    grooves = _smoothstep(-fbm(rng, shape, 30.0, 2), 0.1, 1.1)
    patches = _smoothstep(fbm(rng, shape, 3.0, 3), -0.8, 1.2)
    below_folds = np.clip(1.0 - folds, 0.0, 1.0)
    film = np.float32(strength) * patches
    pool = np.float32(strength) * np.clip(grooves * below_folds * (0.4 + 0.6 * patches), 0.0, 1.0)
    albedo = _mix(albedo, _DYE_FILM_RGB, (0.6 * film).astype(np.float32))
    return _mix(albedo, _DYE_POOL_RGB, (0.9 * pool).astype(np.float32))


def _invivo(rng: np.random.Generator, shape: tuple[int, int], c: tuple[float, float], spec: SynthSpec) -> _Layers:
    """Porcine stomach: deep red mucosa with rugae, vessels, fat, pale dissected submucosa."""
    dx, dy = _grid(shape, c)
    big = fbm(rng, shape, 2.0, 3)
    mid = fbm(rng, shape, 7.0, 3)
    fine = fbm(rng, shape, 45.0, 2)
    mottle = _smoothstep(big + 0.6 * mid, -2.2, 2.2)
    albedo = _mix(np.array([0.46, 0.06, 0.05]), np.array([0.72, 0.20, 0.16]), mottle)
    albedo *= (1.0 + 0.06 * fine)[..., None]
    fat = _smoothstep(fbm(rng, shape, 3.0, 4), 1.1, 1.8)
    albedo = _mix(albedo, np.array([0.74, 0.52, 0.30]), 0.7 * fat)
    # Dissected submucosa: pale, fibrous, nearly grey pink.
    streaks = _stretched_noise(rng, shape, 3.0, rng.uniform(0, np.pi))
    pale = _smoothstep(fbm(rng, shape, 2.0, 5), 1.25, 1.45)
    fibres = np.clip(1.0 + 0.22 * streaks + 0.08 * mid, 0.5, 1.5)[..., None]
    albedo = _mix(albedo, np.array([0.72, 0.50, 0.47]) * fibres, 0.9 * pale)
    deep = cv2.GaussianBlur(_vessels(rng, shape, 12, (5.0, 9.0), (150.0, 450.0)), (0, 0), 3.5)
    albedo = _mix(albedo, np.array([0.25, 0.03, 0.05]), np.clip(0.7 * deep, 0, 1) * (1.0 - pale))
    small = cv2.GaussianBlur(_vessels(rng, shape, 40, (1.0, 2.5), (40.0, 180.0)), (0, 0), 0.8)
    albedo = _mix(albedo, np.array([0.34, 0.03, 0.04]), np.clip(0.7 * small, 0, 1) * (1.0 - pale))
    # Rugae: long soft folds of the stomach wall.
    rugae = _ridges(_stretched_noise(rng, shape, 2.5, rng.uniform(0, np.pi)), 0.5)
    rugae *= _smoothstep(fbm(rng, shape, 2.0, 2), -0.8, 1.0)
    height = (28.0 * big + 9.0 * rugae + 2.0 * mid + 0.12 * fine).astype(np.float32)
    depth = (38.0 + 7.0 * big - 0.025 * dy).astype(np.float32)
    blood = None
    if spec.blood:
        blood = _blood(rng, shape, c, spec, dx, dy, mid, height, depth)
    return _Layers(
        albedo=albedo,
        height=height,
        slope=_tilt(rng, shape, 25.0),
        depth=depth,
        ref_mm=40.0,
        crease=(5.0 * rugae + 3.0 * big).astype(np.float32),
        wet=_gloss(rng, shape, 0.7, 0.4) * (1.0 - 0.5 * pale),
        blood=blood,
    )


def _stretched_noise(rng: np.random.Generator, shape: tuple[int, int], cells: float, angle: float) -> F32:
    """Noise stretched four times along `angle`: folds, fibres."""
    h, w = shape
    big = math.ceil(math.hypot(h, w))
    n = fbm(rng, (big, big // 4 + 2), cells, 3)
    n = cv2.resize(n, (big, big), interpolation=cv2.INTER_CUBIC)
    M = cv2.getRotationMatrix2D((big / 2, big / 2), math.degrees(angle), 1.0)
    M[:, 2] -= [(big - w) / 2, (big - h) / 2]
    return cv2.warpAffine(n, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def _blood(
    rng: np.random.Generator,
    shape: tuple[int, int],
    c: tuple[float, float],
    spec: SynthSpec,
    dx: F32,
    dy: F32,
    mid: F32,
    height: F32,
    depth: F32,
) -> F32:
    """(h, w, 3): when blood reaches each pixel (s; _NEVER: never), how thick it gets (0..1),
    and how it is lit. Pools spread from a few sources and stop, thinning at their rims."""
    h, w = shape
    duration = spec.frame_count / spec.fps
    # Finite, so that bilinear sampling never meets 0 * inf.
    t_appear = np.full(shape, _NEVER, np.float32)
    thickness = np.zeros(shape, np.float32)
    for _ in range(int(rng.integers(2, 4))):
        sx, sy = rng.uniform(0.2, 0.8) * w, rng.uniform(0.35, 0.85) * h
        t0 = rng.uniform(0.3, 0.8) * duration
        speed = rng.uniform(25.0, 60.0)  # px/s
        dist = np.sqrt((dx + np.float32(c[0] - sx)) ** 2 + (dy + np.float32(c[1] - sy)) ** 2)
        reach = dist * np.maximum(1.0 + 0.5 * mid, 0.3) / np.float32(speed)
        limit = rng.uniform(0.6, 1.2) * 90.0 / speed  # pools stop spreading
        t_appear = np.minimum(t_appear, np.where(reach < limit, t0 + reach, _NEVER).astype(np.float32))
        thickness = np.maximum(thickness, _smoothstep(np.float32(limit) - reach, 0.0, 0.5 * limit))
    shade = np.clip(0.6 + 0.02 * (height - cv2.GaussianBlur(height, (0, 0), 8.0)), 0.3, 1.0)
    shade = shade * np.clip((40.0 / depth) ** 2, 0.0, 2.0)
    return np.stack([t_appear, thickness, shade.astype(np.float32)], axis=2)


class TissueMotion:
    """Smooth displacement of the tissue in the canvas: drift, breathing and manual pushes.

    Built on a coarse grid and resized, so a frame's maps cost one resize and one add.
    """

    _CELL = 24

    def __init__(self, rng: np.random.Generator, spec: SynthSpec, canvas: tuple[int, int], margin: int) -> None:
        h, w = canvas
        self.canvas = canvas
        self.margin = margin
        gh, gw = h // self._CELL + 2, w // self._CELL + 2
        duration = spec.frame_count / spec.fps
        self._drift = [
            (spec.drift_px / 3.0 * rng.uniform(0.5, 1.0), rng.uniform(0.03, 0.15), rng.uniform(0, 2 * np.pi))
            for _ in range(6)
        ]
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
            self._pushes.append(
                (field.astype(np.float32) * np.float32(rng.uniform(8.0, 20.0)), centre, rng.uniform(0.8, 2.0))
            )
        self._gshape = (gh, gw)
        base_y, base_x = np.mgrid[0:h, 0:w].astype(np.float32)
        self._base = (base_x + np.float32(margin), base_y + np.float32(margin))
        # Half-resolution pixel i covers canvas pixels 2i and 2i + 1: its centre is at 2i + 0.5.
        hy, hx = np.mgrid[0 : (h + 1) // 2, 0 : (w + 1) // 2].astype(np.float32)
        self._base_half = (2 * hx + np.float32(margin + 0.5), 2 * hy + np.float32(margin + 0.5))

    @staticmethod
    def bound(spec: SynthSpec) -> int:
        """Margin (px) that no displacement exceeds."""
        return math.ceil(spec.drift_px * 1.05 + spec.breathing_px * 2.5 + 20.0 * 1.0 + 12.0)

    def breathing_phase(self, t: float) -> float:
        _, hz, phase = self._breath
        return math.sin(2 * math.pi * hz * t + phase) + 0.25 * math.sin(4 * math.pi * hz * t + 2 * phase)

    def maps(self, t: float) -> tuple[tuple[F32, F32], tuple[F32, F32]]:
        """cv2.remap maps at time t, at full and half resolution: where each canvas pixel
        samples the texture."""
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
        half = cv2.resize(disp, self._base_half[0].shape[::-1], interpolation=cv2.INTER_LINEAR)
        return (
            (self._base[0] + full[..., 0], self._base[1] + full[..., 1]),
            (self._base_half[0] + half[..., 0], self._base_half[1] + half[..., 1]),
        )

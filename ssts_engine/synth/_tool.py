"""The instrument: the true arm's shape, and how it looks (a shaded metal tube with a dark tip).

Shading needs, per pixel, where across the tube it lies and which backbone point is
nearest. Both come from two distance transforms on the tool's crop: one to the projected
centreline (with labels, giving the nearest centreline sample) and one to the silhouette
edge; the ratio of the two is the across-tube coordinate.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from ..geometry import transform_points
from ..kinematics import ArmJoints, Backbone, backbone, constant_curvature_transform
from ..surgery import Arm, Camera

Array = NDArray[np.float64]
F32 = NDArray[np.float32]

_SHAFT_SAMPLES = 10
_S_STEP_MM = 0.25
_S_MAX_MM = 120.0
_FOCUS_NEAR_MM = 13.0  # nearer than this the fixed-focus endoscope blurs


@dataclass(frozen=True)
class ShapeError:
    """How the real arm's shape departs from constant curvature, beyond its joint values.

    `shaft_bend` (rad) bends the straight section in the plane at `shaft_plane` (its set,
    plus contact); `curvature_skew` c makes the bending section's curvature fall linearly
    from (1 + c) to (1 - c) times its mean along the section; `length_scale` stretches it.
    """

    shaft_bend: float = 0.0
    shaft_plane: float = 0.0
    curvature_skew: float = 0.0
    length_scale: float = 1.0

    @property
    def none(self) -> bool:
        return self.shaft_bend == 0.0 and self.curvature_skew == 0.0 and self.length_scale == 1.0


def true_backbone(arm: Arm, joints: ArmJoints, shape: ShapeError) -> Backbone:
    """The real arm's centreline (robot frame). With no shape error it is the model's."""
    if shape.none or joints.insertion <= 0.0:
        return backbone(arm, joints)
    ins = joints.insertion
    points, tangents, s_all = [], [], []
    if shape.shaft_bend != 0.0:
        kappa_s = shape.shaft_bend / ins
        for s in np.linspace(0.0, ins, _SHAFT_SAMPLES + 1):
            T = constant_curvature_transform(kappa_s, shape.shaft_plane, float(s))
            points.append(T[:3, 3])
            tangents.append(T[:3, 2])
            s_all.append(float(s))
        T_shaft = constant_curvature_transform(kappa_s, shape.shaft_plane, ins)
    else:
        points += [np.zeros(3), np.array([0.0, 0.0, ins])]
        tangents += [np.array([0.0, 0.0, 1.0])] * 2
        s_all += [0.0, ins]
        T_shaft = np.eye(4)
        T_shaft[2, 3] = ins
    length = arm.bending_length_mm * shape.length_scale
    p_bend, t_bend, s_bend = _skewed_section(joints.bending, joints.rotation, length, shape.curvature_skew)
    R, o = T_shaft[:3, :3], T_shaft[:3, 3]
    points += list(p_bend[1:] @ R.T + o)
    tangents += list(t_bend[1:] @ R.T)
    s_all += list(ins + s_bend[1:])
    if arm.tip_length_mm > 0:
        points.append(points[-1] + arm.tip_length_mm * tangents[-1])
        tangents.append(tangents[-1])
        s_all.append(ins + length + arm.tip_length_mm)
    T = arm.T_robot_arm
    return Backbone(
        s=np.array(s_all),
        points=transform_points(T, np.array(points)),
        tangents=np.array(tangents) @ T[:3, :3].T,
        radius_mm=arm.radius_mm,
    )


def _skewed_section(
    bending: float, plane: float, length: float, skew: float, samples: int = 16
) -> tuple[Array, Array, Array]:
    """A planar section of total angle `bending` whose curvature falls linearly along it,
    turned into the plane at `plane`; integrated numerically (8 steps per sample)."""
    fine = samples * 8
    s = np.linspace(0.0, length, fine + 1)
    theta = bending / length * (s + skew * (s - s * s / length))
    ds = length / fine
    sin_t, cos_t = np.sin(theta), np.cos(theta)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (sin_t[1:] + sin_t[:-1]) * ds)])
    z = np.concatenate([[0.0], np.cumsum(0.5 * (cos_t[1:] + cos_t[:-1]) * ds)])
    c, sn = np.cos(plane), np.sin(plane)
    pick = slice(0, fine + 1, 8)
    points = np.stack([x * c, x * sn, z], axis=1)[pick]
    tangents = np.stack([sin_t * c, sin_t * sn, cos_t], axis=1)[pick]
    return points, tangents, s[pick]


@dataclass(frozen=True)
class ToolLook:
    """An instrument's material: grey metal, varying along its length (tables over s)."""

    albedo: float
    reflection: float
    specular: float
    albedo_along: Array  # multiplier per _S_STEP_MM of arc length
    specular_along: Array
    sheath_albedo: float = 0.0  # > 0: black plastic over shaft and bending section, the tip bare
    tip_albedo: float = 0.5


def draw_look(
    rng: np.random.Generator,
    albedo: float,
    reflection: float,
    specular: float,
    sheath_albedo: float = 0.0,
    tip_albedo: float = 0.5,
) -> ToolLook:
    n = int(_S_MAX_MM / _S_STEP_MM) + 1

    def smooth(sigma: float, amp: float) -> Array:
        x = rng.standard_normal(n + 64)
        k = np.exp(-0.5 * (np.arange(-32, 33) / sigma) ** 2)
        y = np.convolve(x, k / k.sum(), mode="same")[32 : 32 + n]
        return 1.0 + amp * y / max(float(y.std()), 1e-9)

    return ToolLook(
        albedo=albedo,
        reflection=reflection,
        specular=specular,
        albedo_along=smooth(6.0, 0.06),
        specular_along=np.clip(smooth(10.0, 0.35), 0.2, 2.0),
        sheath_albedo=sheath_albedo,
        tip_albedo=tip_albedo,
    )


@dataclass(frozen=True)
class ToolLayer:
    """A shaded tool on a crop of the canvas: rows y0.., columns x0..; `depth` in mm."""

    x0: int
    y0: int
    rgb: F32
    alpha: F32
    depth: F32


def shade_tool(
    camera: Camera,
    T_cam_robot: Array,
    bb: Backbone,
    silhouette: NDArray[np.uint8],
    look: ToolLook,
    bend_start_mm: float,
    tip_start_mm: float,
    grip_deg: float,
    environment: F32,
    env_scale: int,
) -> ToolLayer | None:
    """Shade one arm whose silhouette (canvas, 0/1) the rasteriser drew.

    `environment` (canvas / env_scale, 3) is the blurred tissue colour the metal mirrors. The shading
    varies smoothly across the tube, so it is computed at half resolution; the edge (alpha)
    comes from the full-resolution silhouette.
    """
    x, y, w, h = cv2.boundingRect(silhouette)
    if w == 0 or h == 0:
        return None
    H, W = silhouette.shape
    pad = 4
    # Even crop corners and sizes, so that half-resolution pixels tile the crop exactly.
    x0, y0 = max(0, x - pad) & ~1, max(0, y - pad) & ~1
    x1, y1 = min(W, (x + w + pad + 1) & ~1), min(H, (y + h + pad + 1) & ~1)
    clipped = _clip_to_near(transform_points(T_cam_robot, bb.points), bb.s, 1.0 + bb.radius_mm)
    if clipped is None:
        return None
    pts, s_vals = _dense_centreline(camera, *clipped, spacing_px=1.4)
    mask = silhouette[y0:y1, x0:x1]
    hh, ww = y1 - y0, x1 - x0
    half_mask = (cv2.resize(mask, (ww // 2, hh // 2), interpolation=cv2.INTER_AREA) > 0).astype(np.uint8)
    # Half-resolution pixel i has its centre at full-resolution coordinate 2i + 0.5.
    uv_half = (pts[:, :2] - np.array([x0, y0]) - 0.5) / 2.0
    geo = _tube_coordinates(uv_half, half_mask)
    if geo is None:
        return None
    py, px, k, a, a_signed = geo
    d = _directions(uv_half)[k]
    s_px = s_vals[k].astype(np.float32)
    z_px = pts[k, 2].astype(np.float32)
    # The environment image is 1/env_scale of the canvas; sample it at these pixels' centres.
    ex = ((x0 + 2.0 * px + 1.0) / env_scale - 0.5).astype(np.float32).reshape(-1, 1)
    ey = ((y0 + 2.0 * py + 1.0) / env_scale - 0.5).astype(np.float32).reshape(-1, 1)
    env = cv2.remap(environment, ex, ey, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(-1, 3)
    colour = _shade(look, a, a_signed, d, s_px, z_px, bend_start_mm, tip_start_mm, grip_deg, env)

    rgb_half = np.zeros((hh // 2, ww // 2, 3), np.float32)
    rgb_half[py, px] = colour
    depth_half = np.full((hh // 2, ww // 2), np.inf, np.float32)
    depth_half[py, px] = z_px
    alpha = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 0.6)
    if float(z_px.min()) < _FOCUS_NEAR_MM:
        rgb_half, alpha = _defocus(rgb_half, alpha, depth_half)
    rgb = cv2.resize(rgb_half, (ww, hh), interpolation=cv2.INTER_LINEAR)
    depth = cv2.resize(depth_half, (ww, hh), interpolation=cv2.INTER_NEAREST)
    return ToolLayer(x0=x0, y0=y0, rgb=rgb, alpha=alpha, depth=depth)


def _tube_coordinates(
    uv: Array, mask: NDArray[np.uint8]
) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp], F32, F32] | None:
    """For the pixels around the silhouette: rows, columns, nearest centreline sample, and
    the across-tube coordinate (0 on the axis, 1 on the edge), unsigned and signed."""
    hh, ww = mask.shape
    # Look for the centreline a little beyond the crop: the tube's axis may leave the image
    # before its side does.
    ext = 24
    rw, rh = ww + 2 * ext, hh + 2 * ext
    iuv = np.rint(uv).astype(np.int64) + ext
    keep = np.flatnonzero((iuv[:, 0] >= 0) & (iuv[:, 0] < rw) & (iuv[:, 1] >= 0) & (iuv[:, 1] < rh))
    if keep.size == 0:
        return None
    idx = np.full((rh, rw), -1, np.int32)
    idx[iuv[keep, 1], iuv[keep, 0]] = keep.astype(np.int32)
    _, labels = cv2.distanceTransformWithLabels(
        (idx < 0).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    centre_flat = np.flatnonzero(idx.ravel() >= 0)  # labels count zero pixels in row-major order
    work = cv2.dilate(mask, np.ones((3, 3), np.uint8))
    py, px = np.nonzero(work)
    ry, rx = py + ext, px + ext
    nearest = centre_flat[labels[ry, rx] - 1]
    k = idx.ravel()[nearest]
    cy, cx = np.divmod(nearest, rw)
    vx, vy = (rx - cx).astype(np.float32), (ry - cy).astype(np.float32)
    dist_c = np.sqrt(vx * vx + vy * vy)
    dist_e = cv2.distanceTransform(mask, cv2.DIST_L2, 3)[py, px]
    inside = mask[py, px] > 0
    a = np.where(inside, dist_c / np.maximum(dist_c + dist_e, 1e-3), 1.0).astype(np.float32)
    d = _directions(uv)[k]
    side = np.where(d[:, 0] * vy - d[:, 1] * vx >= 0, 1.0, -1.0).astype(np.float32)
    return py, px, k, a, side * a


def _directions(uv: Array) -> F32:
    d = np.gradient(uv, axis=0)
    return (d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)).astype(np.float32)


def _shade(
    look: ToolLook,
    a: F32,
    a_signed: F32,
    d: F32,
    s_px: F32,
    z_px: F32,
    bend_start_mm: float,
    tip_start_mm: float,
    grip_deg: float,
    env: F32,
) -> F32:
    """Colour (n, 3) of tube pixels from where they lie across (a) and along (s) the tube."""
    facing = np.sqrt(np.maximum(1.0 - a * a, 0.0))
    table = np.clip(s_px / _S_STEP_MM, 0, look.albedo_along.size - 1).astype(np.int32)
    albedo = (look.albedo * look.albedo_along[table]).astype(np.float32)
    # The bending section's vertebrae show as faint rings under the sheath.
    in_bend = (s_px > bend_start_mm) & (s_px < tip_start_mm)
    rings = 1.0 - 0.12 * (0.5 + 0.5 * np.cos(2 * np.pi * (s_px - bend_start_mm) / 1.3)) ** 4
    albedo = np.where(in_bend, albedo * rings, albedo)
    tip = s_px >= tip_start_mm - 0.3
    if look.sheath_albedo > 0.0:
        along = albedo / np.float32(look.albedo)
        albedo = np.where(tip, look.tip_albedo * along, look.sheath_albedo * along).astype(np.float32)
    else:
        albedo = np.where(tip, 0.3 * albedo, albedo)
    slit = 0.05 + 0.22 * min(max(grip_deg, 0.0), 60.0) / 60.0
    jaw_gap = tip & (np.abs(a_signed) < slit) & (s_px > tip_start_mm + 1.5)
    albedo = np.where(jaw_gap, 0.04, albedo)

    # Two light guides beside the lens: two close stripes, offset with the tube's direction.
    perp_x, perp_y = -d[:, 1], d[:, 0]
    spec = np.zeros_like(a)
    for (lx, ly), strength in (((0.55, -0.83), 1.0), ((-0.7, -0.7), 0.6)):
        centre = 0.12 * (perp_x * lx + perp_y * ly)
        spec += np.float32(strength) * np.exp(-np.minimum(((a_signed - centre) / 0.1) ** 2, 60.0))
    spec *= (look.specular * look.specular_along[table]).astype(np.float32)
    falloff = np.clip((30.0 / np.maximum(z_px, 1.0)) ** 2, 0.15, 3.0)
    fresnel = look.reflection * (0.4 + 0.6 * a**4)
    if look.sheath_albedo > 0.0:
        # Glossy plastic: duller highlights and a weaker mirror than metal; the tip is polished steel.
        spec = np.where(tip, 1.5 * spec, 0.55 * spec)
        fresnel = np.where(tip, 1.2 * fresnel, 0.35 * fresnel)
    else:
        spec = np.where(tip, 0.5 * spec, spec)
    tint = np.array([0.97, 0.99, 1.03], np.float32)
    diffuse = (albedo * (0.2 + 0.8 * facing))[:, None] * tint
    return ((diffuse + 0.7 * spec[:, None]) * falloff[:, None] + fresnel[:, None] * env * 1.4).astype(np.float32)


def _defocus(rgb_half: F32, alpha: F32, depth_half: F32) -> tuple[F32, F32]:
    """Close to the lens the tool is out of focus: blend toward a blurred copy."""
    sigma = 2.0  # half-resolution pixels
    near = np.where(np.isfinite(depth_half), np.clip((_FOCUS_NEAR_MM - depth_half) / 7.0, 0.0, 1.0), 0.0)
    near = cv2.GaussianBlur(near.astype(np.float32), (0, 0), sigma)
    hh, ww = alpha.shape
    alpha_half = cv2.resize(alpha, (ww // 2, hh // 2), interpolation=cv2.INTER_AREA)
    rgb_b = cv2.GaussianBlur(rgb_half * alpha_half[..., None], (0, 0), sigma)
    alpha_b = cv2.GaussianBlur(alpha_half, (0, 0), sigma)
    rgb_b = rgb_b / np.maximum(alpha_b, 1e-3)[..., None]
    rgb = rgb_half + (rgb_b - rgb_half) * near[..., None]
    near_full = cv2.resize(near, (ww, hh), interpolation=cv2.INTER_LINEAR)
    alpha_b_full = cv2.resize(alpha_b, (ww, hh), interpolation=cv2.INTER_LINEAR)
    return rgb.astype(np.float32), (alpha + (alpha_b_full - alpha) * near_full).astype(np.float32)


def _clip_to_near(p_cam: Array, s: Array, near: float) -> tuple[Array, Array] | None:
    """The centreline in front of the near plane, cut where it crosses it (as the rasteriser)."""
    front = p_cam[:, 2] > near
    if not front.any():
        return None
    pts, arc = [], []
    for j in range(len(p_cam)):
        if front[j]:
            pts.append(p_cam[j])
            arc.append(s[j])
            continue
        for n in (j - 1, j + 1):
            if 0 <= n < len(p_cam) and front[n]:
                t = (near + 1e-6 - p_cam[j, 2]) / (p_cam[n, 2] - p_cam[j, 2])
                pts.append(p_cam[j] + t * (p_cam[n] - p_cam[j]))
                arc.append(s[j] + t * (s[n] - s[j]))
                break
    if len(pts) < 2:
        return None
    return np.array(pts), np.array(arc)


def _dense_centreline(camera: Camera, p_cam: Array, s: Array, spacing_px: float) -> tuple[Array, Array]:
    """Samples at most `spacing_px` apart in the image: (n, 3) with u, v, z, and arc length."""
    z = p_cam[:, 2]
    u = camera.fx * p_cam[:, 0] / z + camera.cx
    v = camera.fy * p_cam[:, 1] / z + camera.cy
    seg = np.hypot(np.diff(u), np.diff(v))
    counts = np.clip(np.ceil(seg / spacing_px).astype(np.int64), 1, 4000)
    t = np.concatenate([np.arange(c) / c for c in counts] + [np.array([0.0])])
    i = np.concatenate([np.full(c, j) for j, c in enumerate(counts)] + [np.array([len(seg) - 1])])
    t[-1] = 1.0
    p = p_cam[i] + t[:, None] * (p_cam[i + 1] - p_cam[i])
    s_out = s[i] + t * (s[i + 1] - s[i])
    pz = p[:, 2]
    uv = np.stack([camera.fx * p[:, 0] / pz + camera.cx, camera.fy * p[:, 1] / pz + camera.cy, pz], axis=1)
    return uv, s_out


def arm_sections(arm: Arm, joints: ArmJoints, shape: ShapeError) -> tuple[float, float]:
    """Arc lengths (mm) where the bending section and the rigid tip start."""
    ins = max(0.0, joints.insertion)
    return ins, ins + arm.bending_length_mm * (1.0 if shape.none else shape.length_scale)

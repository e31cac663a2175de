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


def true_backbone(arm: Arm, joints: ArmJoints, shaft_bend: float, shaft_plane: float) -> Backbone:
    """The real arm's centreline (robot frame): the model's, with the straight section bent
    by `shaft_bend` radians in the plane at `shaft_plane` when tissue pushes on it."""
    if shaft_bend == 0.0 or joints.insertion <= 0.0:
        return backbone(arm, joints)
    ins = joints.insertion
    kappa_s = shaft_bend / ins
    kappa_b = joints.bending / arm.bending_length_mm
    points, tangents, s_all = [], [], []
    for s in np.linspace(0.0, ins, _SHAFT_SAMPLES + 1):
        T = constant_curvature_transform(kappa_s, shaft_plane, float(s))
        points.append(T[:3, 3])
        tangents.append(T[:3, 2])
        s_all.append(float(s))
    T_shaft = constant_curvature_transform(kappa_s, shaft_plane, ins)
    for s in np.linspace(0.0, arm.bending_length_mm, 17)[1:]:
        T = T_shaft @ constant_curvature_transform(kappa_b, joints.rotation, float(s))
        points.append(T[:3, 3])
        tangents.append(T[:3, 2])
        s_all.append(ins + float(s))
    T_end = T_shaft @ constant_curvature_transform(kappa_b, joints.rotation, arm.bending_length_mm)
    if arm.tip_length_mm > 0:
        points.append(T_end[:3, 3] + arm.tip_length_mm * T_end[:3, 2])
        tangents.append(T_end[:3, 2])
        s_all.append(ins + arm.bending_length_mm + arm.tip_length_mm)
    T = arm.T_robot_arm
    return Backbone(
        s=np.array(s_all),
        points=transform_points(T, np.array(points)),
        tangents=np.array(tangents) @ T[:3, :3].T,
        radius_mm=arm.radius_mm,
    )


@dataclass(frozen=True)
class ToolLook:
    """An instrument's material: grey metal, varying along its length (tables over s)."""

    albedo: float
    reflection: float
    specular: float
    albedo_along: Array  # multiplier per _S_STEP_MM of arc length
    specular_along: Array


def draw_look(rng: np.random.Generator, albedo: float, reflection: float, specular: float) -> ToolLook:
    n = int(_S_MAX_MM / _S_STEP_MM) + 1
    def smooth(sigma: float, amp: float) -> Array:
        x = rng.standard_normal(n + 64)
        k = np.exp(-0.5 * (np.arange(-32, 33) / sigma) ** 2)
        y = np.convolve(x, k / k.sum(), mode="same")[32 : 32 + n]
        return 1.0 + amp * y / max(float(y.std()), 1e-9)
    return ToolLook(
        albedo=albedo, reflection=reflection, specular=specular,
        albedo_along=smooth(6.0, 0.06), specular_along=np.clip(smooth(10.0, 0.35), 0.2, 2.0),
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
) -> ToolLayer | None:
    """Shade one arm whose silhouette (canvas, 0/1) the rasteriser drew.

    `environment` (canvas, 3) is the blurred tissue colour the metal mirrors.
    """
    x, y, w, h = cv2.boundingRect(silhouette)
    if w == 0 or h == 0:
        return None
    H, W = silhouette.shape
    pad = 4
    x0, y0 = max(0, x - pad), max(0, y - pad)
    x1, y1 = min(W, x + w + pad), min(H, y + h + pad)
    clipped = _clip_to_near(transform_points(T_cam_robot, bb.points), bb.s, 1.0 + bb.radius_mm)
    if clipped is None:
        return None
    pts, s_vals = _dense_centreline(camera, *clipped)
    # Look for the centreline a little beyond the crop: the tube's axis may leave the image
    # before its side does.
    ext = 48
    rx0, ry0 = x0 - ext, y0 - ext
    rw, rh = x1 - x0 + 2 * ext, y1 - y0 + 2 * ext
    uv = np.rint(pts[:, :2]).astype(np.int64) - np.array([rx0, ry0])
    keep = np.flatnonzero((uv[:, 0] >= 0) & (uv[:, 0] < rw) & (uv[:, 1] >= 0) & (uv[:, 1] < rh))
    if keep.size == 0:
        return None
    direction = np.gradient(pts[:, :2], axis=0)
    direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-9)
    idx = np.full((rh, rw), -1, np.int32)
    idx[uv[keep, 1], uv[keep, 0]] = keep.astype(np.int32)
    _, labels = cv2.distanceTransformWithLabels(
        (idx < 0).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    centre_flat = np.flatnonzero(idx.ravel() >= 0)  # labels count zero pixels in row-major order

    mask = silhouette[y0:y1, x0:x1]
    work = cv2.dilate(mask, np.ones((5, 5), np.uint8))
    py, px = np.nonzero(work)
    ry, rx = py + ext, px + ext
    nearest = centre_flat[labels[ry, rx] - 1]
    k = idx.ravel()[nearest]
    cy_, cx_ = np.divmod(nearest, rw)
    vx, vy = (rx - cx_).astype(np.float32), (ry - cy_).astype(np.float32)
    dist_c = np.sqrt(vx * vx + vy * vy)
    dist_e = cv2.distanceTransform(mask, cv2.DIST_L2, 3)[py, px]
    inside = mask[py, px] > 0
    a = np.where(inside, dist_c / np.maximum(dist_c + dist_e, 1e-3), 1.0).astype(np.float32)
    d = direction[k].astype(np.float32)
    side = np.where(d[:, 0] * vy - d[:, 1] * vx >= 0, 1.0, -1.0).astype(np.float32)
    a_signed = side * a
    s_px = s_vals[k].astype(np.float32)
    z_px = pts[k, 2].astype(np.float32)
    colour = _shade(look, a, a_signed, d, s_px, z_px, bend_start_mm, tip_start_mm, grip_deg,
                    environment[py + y0, px + x0])

    hh, ww = y1 - y0, x1 - x0
    rgb = np.zeros((hh, ww, 3), np.float32)
    rgb[py, px] = colour
    depth = np.full((hh, ww), np.inf, np.float32)
    depth[py, px] = z_px
    alpha = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 0.6)
    if float(z_px.min()) < 13.0:
        rgb, alpha = _defocus(rgb, alpha, depth)
    return ToolLayer(x0=x0, y0=y0, rgb=rgb, alpha=alpha, depth=depth)


def _shade(look: ToolLook, a: F32, a_signed: F32, d: F32, s_px: F32, z_px: F32,
           bend_start_mm: float, tip_start_mm: float, grip_deg: float, env: F32) -> F32:
    """Colour (n, 3) of tube pixels from where they lie across (a) and along (s) the tube."""
    facing = np.sqrt(np.maximum(1.0 - a * a, 0.0))
    table = np.clip(s_px / _S_STEP_MM, 0, look.albedo_along.size - 1).astype(np.int32)
    albedo = (look.albedo * look.albedo_along[table]).astype(np.float32)
    # The bending section's vertebrae show as faint rings under the sheath.
    in_bend = (s_px > bend_start_mm) & (s_px < tip_start_mm)
    rings = 1.0 - 0.12 * (0.5 + 0.5 * np.cos(2 * np.pi * (s_px - bend_start_mm) / 1.3)) ** 4
    albedo = np.where(in_bend, albedo * rings, albedo)
    tip = s_px >= tip_start_mm - 0.3
    albedo = np.where(tip, 0.3 * albedo, albedo)
    slit = 0.05 + 0.22 * min(max(grip_deg, 0.0), 60.0) / 60.0
    jaw_gap = tip & (np.abs(a_signed) < slit) & (s_px > tip_start_mm + 1.5)
    albedo = np.where(jaw_gap, 0.04, albedo)

    # Two light guides beside the lens: two close stripes, offset with the tube's direction.
    perp_x, perp_y = -d[:, 1], d[:, 0]
    spec = np.zeros_like(a)
    for (lx, ly), strength in (((0.55, -0.83), 1.0), ((-0.7, -0.7), 0.6)):
        centre = 0.12 * (perp_x * lx + perp_y * ly)
        spec += np.float32(strength) * np.exp(-(((a_signed - centre) / 0.1) ** 2))
    spec *= (look.specular * look.specular_along[table]).astype(np.float32)
    spec = np.where(tip, 0.5 * spec, spec)

    falloff = np.clip((30.0 / np.maximum(z_px, 1.0)) ** 2, 0.15, 3.0)
    fresnel = look.reflection * (0.4 + 0.6 * a**4)
    tint = np.array([0.97, 0.99, 1.03], np.float32)
    diffuse = (albedo * (0.2 + 0.8 * facing))[:, None] * tint
    return ((diffuse + 0.7 * spec[:, None]) * falloff[:, None] + fresnel[:, None] * env * 1.4).astype(
        np.float32
    )


def _defocus(rgb: F32, alpha: F32, depth: F32) -> tuple[F32, F32]:
    """Close to the lens the tool is out of focus: blend toward a blurred copy."""
    sigma = 4.0
    near = np.where(np.isfinite(depth), np.clip((13.0 - depth) / 7.0, 0.0, 1.0), 0.0).astype(np.float32)
    rgb_b = cv2.GaussianBlur(rgb * alpha[..., None], (0, 0), sigma)
    alpha_b = cv2.GaussianBlur(alpha, (0, 0), sigma)
    rgb_b = rgb_b / np.maximum(alpha_b, 1e-3)[..., None]
    near = cv2.GaussianBlur(near, (0, 0), sigma)
    return rgb + (rgb_b - rgb) * near[..., None], alpha + (alpha_b - alpha) * near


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


def _dense_centreline(camera: Camera, p_cam: Array, s: Array) -> tuple[Array, Array]:
    """Samples at most ~0.7 px apart in the image: (n, 3) with u, v, z, and their arc length."""
    z = p_cam[:, 2]
    u = camera.fx * p_cam[:, 0] / z + camera.cx
    v = camera.fy * p_cam[:, 1] / z + camera.cy
    seg = np.hypot(np.diff(u), np.diff(v))
    counts = np.clip(np.ceil(seg / 0.7).astype(np.int64), 1, 4000)
    t = np.concatenate([np.arange(c) / c for c in counts] + [np.array([0.0])])
    i = np.concatenate([np.full(c, j) for j, c in enumerate(counts)] + [np.array([len(seg) - 1])])
    t[-1] = 1.0
    p = p_cam[i] + t[:, None] * (p_cam[i + 1] - p_cam[i])
    s_out = s[i] + t * (s[i + 1] - s[i])
    pz = p[:, 2]
    uv = np.stack([camera.fx * p[:, 0] / pz + camera.cx, camera.fy * p[:, 1] / pz + camera.cy, pz], axis=1)
    return uv, s_out


def arm_sections(arm: Arm, joints: ArmJoints) -> tuple[float, float]:
    """Arc lengths (mm) where the bending section and the rigid tip start."""
    ins = max(0.0, joints.insertion)
    return ins, ins + arm.bending_length_mm


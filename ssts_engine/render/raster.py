"""Analytic silhouette rasteriser: the tube's projection, exact up to the backbone sampling.

A tube between two backbone samples is the convex hull of its two end discs; perspective
projection keeps convex sets convex, so the image of each piece is the convex hull of its
two projected rings, and the silhouette is the union of those hulls. Each hull is filled
on its own (one fillPoly over all hulls would cancel where they overlap).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import NDArray

from ..geometry import transform_points
from ..kinematics import ArmJoints, Backbone, backbone
from ..surgery import Arm, Camera

Array = NDArray[np.float64]

_RING_POINTS = 24
_SHIFT = 4  # sub-pixel bits for cv2.fillConvexPoly
_NEAR_MM = 0.5  # the mesh backend's near plane
_LIMIT_PX = 1e5  # beyond this, a hull is cut to the image box before the int32 shift
# OpenCV fills pixels that the edge touches, about half a pixel beyond the true boundary.
_EDGE_BIAS_PX = 0.5
_ANGLES = np.linspace(0.0, 2.0 * np.pi, _RING_POINTS, endpoint=False)
# Circumscribe the polygon (radius / cos(pi/k) would overshoot at the vertices; pi/k / sin(pi/k)
# matches the circle's area), so the sampled ring neither under- nor over-covers on average.
_RING_GAIN = (np.pi / _RING_POINTS) / np.sin(np.pi / _RING_POINTS)
_COS, _SIN = _RING_GAIN * np.cos(_ANGLES), _RING_GAIN * np.sin(_ANGLES)


@dataclass(frozen=True)
class Tube:
    """A tube around a centreline, in the robot frame."""

    points: Array  # (n, 3)
    tangents: Array  # (n, 3)
    radius_mm: float

    @staticmethod
    def from_backbone(b: Backbone) -> Tube:
        return Tube(points=b.points, tangents=b.tangents, radius_mm=b.radius_mm)

    @cached_property
    def ring_offsets(self) -> Array:
        """Unit circles (n, k, 3) around the centreline, normal to it, in the robot frame;
        computed once, since a rigid transform maps them to the camera frame unchanged."""
        u, v = _ring_basis(self.tangents)
        return _COS[None, :, None] * u[:, None, :] + _SIN[None, :, None] * v[:, None, :]


def tubes_for_frame(arms: Sequence[Arm], joints: Sequence[ArmJoints]) -> list[Tube]:
    """The tubes of all arms for one frame's joint values."""
    return [Tube.from_backbone(backbone(a, q)) for a, q in zip(arms, joints, strict=True)]


def _ring_basis(tangents: Array) -> tuple[Array, Array]:
    helper = np.where(np.abs(tangents[:, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(tangents, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(tangents, u)
    return u, v


def _clip_piece(points: Array, front: NDArray[np.bool_], near: float) -> Array:
    """The part z >= near of the convex hull of `points`: the points in front, and where
    every segment from one in front to one behind meets the plane."""
    a, b = points[front], points[~front]
    t = (near - a[:, None, 2]) / (b[None, :, 2] - a[:, None, 2])
    cut = a[:, None, :] + t[..., None] * (b[None, :, :] - a[:, None, :])
    out = np.concatenate([a, cut.reshape(-1, 3)])
    out[:, 2] = np.maximum(out[:, 2], near)
    return out


def _clip_polygon_to_box(poly: Array, lo: Array, hi: Array) -> Array:
    """Sutherland-Hodgman: a convex polygon (m, 2) cut to the box [lo, hi], so that huge
    projections near the lens stay inside int32 once shifted."""
    for axis in (0, 1):
        for bound, sign in ((lo[axis], 1.0), (hi[axis], -1.0)):
            if len(poly) == 0:
                return poly
            d = sign * (poly[:, axis] - bound)
            q, dq = np.roll(poly, -1, axis=0), np.roll(d, -1)
            keep = d >= 0
            cross = keep != (dq >= 0)
            t = np.where(cross, d / np.where(cross, d - dq, 1.0), 0.0)
            pts = np.stack([poly, poly + t[:, None] * (q - poly)], axis=1)
            poly = pts[np.stack([keep, cross], axis=1)]
    return poly


def rasterize_tubes(
    tubes: Sequence[Tube],
    camera: Camera,
    T_cam_robot: Array,
    out: NDArray[np.uint8] | None = None,
    value: int = 1,
) -> NDArray[np.uint8]:
    """Silhouette (height, width) uint8 of the tubes, `value` inside, 0 outside.

    `camera` sets the grid (use `Camera.scaled` for reduced images). Parts behind the
    camera are clipped exactly at a near plane 0.5 mm in front of the lens; parts outside
    the image are cut by the raster.
    """
    mask = np.zeros((camera.height, camera.width), np.uint8) if out is None else out
    f = 0.5 * (camera.fx + camera.fy)
    scale = float(1 << _SHIFT)
    box_lo = np.array([-2.0, -2.0])
    box_hi = np.array([camera.width + 1.0, camera.height + 1.0])
    for tube in tubes:
        p_cam = transform_points(T_cam_robot, tube.points)
        offsets = tube.ring_offsets @ T_cam_robot[:3, :3].T
        depth = np.maximum(p_cam[:, 2], _NEAR_MM)
        radius = np.maximum(tube.radius_mm - _EDGE_BIAS_PX * depth / f, 0.25 * tube.radius_mm)
        rings = p_cam[:, None, :] + radius[:, None, None] * offsets  # (n, k, 3)
        front = rings[..., 2] > _NEAR_MM
        if not front.any():
            continue
        z = np.maximum(rings[..., 2], _NEAR_MM)
        pix = np.stack([camera.fx * rings[..., 0] / z + camera.cx, camera.fy * rings[..., 1] / z + camera.cy], axis=-1)
        huge = np.asarray(np.abs(pix).max(axis=(1, 2)) > _LIMIT_PX)
        ipix = np.round(np.clip(pix, -_LIMIT_PX, _LIMIT_PX) * scale).astype(np.int32)
        ring_in_front = np.asarray(front.all(axis=1))
        for i in range(len(rings) - 1):
            if ring_in_front[i] and ring_in_front[i + 1] and not (huge[i] or huge[i + 1]):
                hull = cv2.convexHull(np.concatenate([ipix[i], ipix[i + 1]]))
                cv2.fillConvexPoly(mask, hull, value, lineType=cv2.LINE_8, shift=_SHIFT)
                continue
            # A piece crossing the near plane, or projecting far beyond the image.
            piece_front = front[i : i + 2].ravel()
            if not piece_front.any():
                continue
            p3 = rings[i : i + 2].reshape(-1, 3)
            if not piece_front.all():
                p3 = _clip_piece(p3, piece_front, _NEAR_MM)
            flat = np.stack(
                [camera.fx * p3[:, 0] / p3[:, 2] + camera.cx, camera.fy * p3[:, 1] / p3[:, 2] + camera.cy], axis=1
            )
            hull2 = cv2.convexHull(flat.astype(np.float32))[:, 0, :].astype(np.float64)
            hull2 = _clip_polygon_to_box(hull2, box_lo, box_hi)
            if len(hull2) >= 3:
                polygon = np.round(hull2 * scale).astype(np.int32)
                cv2.fillConvexPoly(mask, polygon, value, lineType=cv2.LINE_8, shift=_SHIFT)
    return mask

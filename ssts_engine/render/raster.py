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
_NEAR_MM = 1.0
# OpenCV fills pixels that the edge touches, about half a pixel beyond the true boundary.
_EDGE_BIAS_PX = 0.5
_ANGLES = np.linspace(0.0, 2.0 * np.pi, _RING_POINTS, endpoint=False)
_COS, _SIN = np.cos(_ANGLES), np.sin(_ANGLES)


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


def _clip_to_near(points: Array, near: float) -> tuple[Array, NDArray[np.bool_]]:
    """Move samples behind the near plane onto it along the centreline.

    Returns the new points and which consecutive pieces keep any visible part.
    """
    z = points[:, 2]
    front = z > near
    keep = front[:-1] | front[1:]
    out = points.copy()
    for i in np.flatnonzero(~front):
        # Pull a hidden sample toward its visible neighbour, onto the near plane.
        for j in (i - 1, i + 1):
            if 0 <= j < len(points) and front[j]:
                a, b = points[i], points[j]
                t = (near - a[2]) / (b[2] - a[2])
                out[i] = a + t * (b - a)
                break
    return out, keep


def rasterize_tubes(
    tubes: Sequence[Tube],
    camera: Camera,
    T_cam_robot: Array,
    out: NDArray[np.uint8] | None = None,
    value: int = 1,
) -> NDArray[np.uint8]:
    """Silhouette (height, width) uint8 of the tubes, `value` inside, 0 outside.

    `camera` sets the grid (use `Camera.scaled` for reduced images). Parts behind the
    camera are clipped at a near plane; parts outside the image are cut by the raster.
    """
    mask = np.zeros((camera.height, camera.width), np.uint8) if out is None else out
    f = 0.5 * (camera.fx + camera.fy)
    scale = float(1 << _SHIFT)
    limit = 1e5  # keep shifted coordinates inside int32
    for tube in tubes:
        p_cam = transform_points(T_cam_robot, tube.points)
        near = _NEAR_MM + tube.radius_mm
        if not np.any(p_cam[:, 2] > near):
            continue
        p_cam, keep = _clip_to_near(p_cam, near)
        offsets = tube.ring_offsets @ T_cam_robot[:3, :3].T
        radius = np.maximum(tube.radius_mm - _EDGE_BIAS_PX * p_cam[:, 2] / f, 0.25 * tube.radius_mm)
        rings = p_cam[:, None, :] + radius[:, None, None] * offsets  # (n, k, 3)
        z = np.maximum(rings[..., 2], 1e-6)
        px = camera.fx * rings[..., 0] / z + camera.cx
        py = camera.fy * rings[..., 1] / z + camera.cy
        pix = np.stack([px, py], axis=-1)
        pix = np.clip(pix * scale, -limit * scale, limit * scale).astype(np.int32)
        for i in np.flatnonzero(keep):
            piece = np.concatenate([pix[i], pix[i + 1]], axis=0)
            hull = cv2.convexHull(piece)
            cv2.fillConvexPoly(mask, hull, value, lineType=cv2.LINE_8, shift=_SHIFT)
    return mask

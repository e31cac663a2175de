"""Constant-curvature kinematics of a STRAS-like continuum arm (Webster & Jones 2010).

An arm is, from its channel exit along z: a straight section as long as the insertion, a
bending section of constant curvature whose total angle is the bending joint, in the plane
at angle `rotation` about z, and a rigid straight tip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .geometry import transform_points
from .surgery import Arm

Array = NDArray[np.float64]


@dataclass(frozen=True)
class ArmJoints:
    """One arm's joint values in engine units: radians and millimetres."""

    rotation: float
    insertion: float
    bending: float


@dataclass(frozen=True)
class Backbone:
    """Samples of an arm's centreline: `s` (n,) arc length from the channel exit (mm),
    `points` (n, 3) and unit `tangents` (n, 3) in the frame they were expressed in."""

    s: Array
    points: Array
    tangents: Array
    radius_mm: float


def _rz(phi: float) -> Array:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def constant_curvature_transform(kappa: float, phi: float, s: float) -> Array:
    """Webster & Jones' T(s) = Rz(phi) * Tplanar(kappa, s) * Rz(-phi) for one segment.

    Exact at kappa = 0: sin(ks)/k and (1 - cos ks)/k are written with sinc.
    """
    ks = kappa * s
    sin_over_k = s * np.sinc(ks / np.pi)
    one_minus_cos_over_k = 0.5 * kappa * s * s * np.sinc(ks / (2.0 * np.pi)) ** 2
    planar = np.array(
        [
            [np.cos(ks), 0.0, np.sin(ks), one_minus_cos_over_k],
            [0.0, 1.0, 0.0, 0.0],
            [-np.sin(ks), 0.0, np.cos(ks), sin_over_k],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )
    return _rz(phi) @ planar @ _rz(-phi)


def backbone_in_arm_frame(
    arm: Arm, joints: ArmJoints, bending_samples: int = 16
) -> Backbone:
    """Centreline samples in the arm (channel exit) frame.

    Negative insertions count as 0: the bending section cannot bend inside the channel.
    The straight parts need only their end points: a straight tube is the convex hull of
    its end discs, which is how the rasteriser draws it.
    """
    if bending_samples < 1:
        raise ValueError(f"bending_samples must be at least 1, got {bending_samples}")
    insertion = max(0.0, joints.insertion)
    L = arm.bending_length_mm
    kappa = joints.bending / L
    phi = joints.rotation
    z = np.array([0.0, 0.0, 1.0])

    s_bend = np.linspace(0.0, L, bending_samples + 1)
    points, tangents, s_all = [np.zeros(3)], [z], [0.0]
    for s in s_bend:
        T = constant_curvature_transform(kappa, phi, float(s))
        points.append(T[:3, 3] + insertion * z)
        tangents.append(T[:3, 2])
        s_all.append(insertion + s)
    T_end = constant_curvature_transform(kappa, phi, L)
    if arm.tip_length_mm > 0:
        points.append(T_end[:3, 3] + insertion * z + arm.tip_length_mm * T_end[:3, 2])
        tangents.append(T_end[:3, 2])
        s_all.append(insertion + L + arm.tip_length_mm)
    pts = np.array(points)
    tan = np.array(tangents)
    s_arr = np.array(s_all)
    if insertion == 0.0:
        # The straight section is empty: drop the duplicated exit point.
        pts, tan, s_arr = pts[1:], tan[1:], s_arr[1:]
    return Backbone(s=s_arr, points=pts, tangents=tan, radius_mm=arm.radius_mm)


def backbone(arm: Arm, joints: ArmJoints, bending_samples: int = 16) -> Backbone:
    """Centreline samples in the robot frame (through the arm's `T_robot_arm`)."""
    local = backbone_in_arm_frame(arm, joints, bending_samples)
    T = arm.T_robot_arm
    return Backbone(
        s=local.s,
        points=transform_points(T, local.points),
        tangents=local.tangents @ T[:3, :3].T,
        radius_mm=local.radius_mm,
    )


def joints_from_raw(arm: Arm, rotation: float, insertion: float, bending: float) -> ArmJoints:
    """Convert joint values in the log's units (per `arm.units`) to radians and mm."""
    return ArmJoints(
        rotation=rotation * arm.angle_scale,
        insertion=insertion * arm.length_scale,
        bending=bending * arm.angle_scale,
    )

"""Rigid transforms: rotation vectors, inverses, and hand-eye corrections in the camera frame.

A transform is named `T_a_b`: it maps points of frame b into frame a (`p_a = T_a_b @ p_b`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def rotation_matrix(rotvec: Array) -> Array:
    """Rodrigues' formula: rotation vector (axis * angle, radians) -> 3x3 matrix."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    theta = float(np.linalg.norm(rotvec))
    K = np.array(
        [[0.0, -rotvec[2], rotvec[1]], [rotvec[2], 0.0, -rotvec[0]], [-rotvec[1], rotvec[0], 0.0]]
    )
    if theta < 1e-12:
        return np.eye(3) + K
    # sin(t)/t and (1-cos t)/t^2 written so that small angles stay accurate.
    a = np.sin(theta) / theta
    b = 2.0 * np.sin(theta / 2.0) ** 2 / theta**2
    return np.eye(3) + a * K + b * (K @ K)


def rotation_vector(R: Array) -> Array:
    """Inverse of `rotation_matrix` (angle in [0, pi]).

    The angle comes from atan2(sin, cos), not arccos of the trace, which loses half the
    digits near 0 and pi; near pi the axis comes from the symmetric part, signed by the
    antisymmetric one.
    """
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    sin_t = 0.5 * float(np.linalg.norm(w))
    cos_t = 0.5 * (float(np.trace(R)) - 1.0)
    theta = float(np.arctan2(sin_t, cos_t))
    if cos_t > -0.9:
        return w * (theta / (2.0 * sin_t)) if sin_t > 0.0 else w / 2.0
    B = 0.5 * (R + R.T) - cos_t * np.eye(3)
    axis = B[:, int(np.argmax(np.diag(B)))]
    axis = axis / np.linalg.norm(axis)
    return -axis * theta if axis @ w < 0 else axis * theta


def make_transform(R: Array, t: Array) -> Array:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_transform(T: Array) -> Array:
    R = T[:3, :3]
    return make_transform(R.T, -R.T @ T[:3, 3])


def transform_points(T_a_b: Array, p_b: Array) -> Array:
    """Map points (n, 3) of frame b into frame a."""
    return np.asarray(p_b) @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def camera_correction(rotvec: Array, translation: Array, pivot_cam: Array) -> Array:
    """A correction applied on the camera side of `T_cam_robot`.

    It rotates by `rotvec` about `pivot_cam` (a point in front of the lens, in the camera
    frame) and then translates by `translation`: rotation and translation stay decoupled
    whatever the distance of the robot frame's origin.
    Returns `T_cam_cam0`, to be used as `T_cam_robot = T_cam_cam0 @ T_cam0_robot`.
    """
    R = rotation_matrix(rotvec)
    pivot = np.asarray(pivot_cam, dtype=np.float64)
    return make_transform(R, pivot - R @ pivot + np.asarray(translation, dtype=np.float64))


def correction_between(T_from: Array, T_to: Array, pivot_cam: Array) -> tuple[Array, Array]:
    """The (rotvec, translation) about `pivot_cam` that maps `T_from` onto `T_to`."""
    D = T_to @ invert_transform(T_from)
    R = D[:3, :3]
    pivot = np.asarray(pivot_cam, dtype=np.float64)
    translation = D[:3, 3] - (pivot - R @ pivot)
    return rotation_vector(R), translation


def pose_error(T_est: Array, T_true: Array, pivot_cam: Array) -> tuple[float, float]:
    """Rotation error (deg) and translation error (mm) of a hand-eye estimate.

    The translation error is how far the estimate moves the point that the true transform
    puts at `pivot_cam` (the arms' workspace), which is what the image sees; the error of
    the robot origin itself would grow with its distance from the camera.
    """
    rotvec, translation = correction_between(T_true, T_est, pivot_cam)
    return float(np.degrees(np.linalg.norm(rotvec))), float(np.linalg.norm(translation))

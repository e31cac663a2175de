"""Rigid transforms and hand-eye corrections, against scipy's Rotation as the reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.spatial.transform import Rotation

from ssts_engine.geometry import (
    camera_correction,
    correction_between,
    invert_transform,
    make_transform,
    pose_error,
    rotation_matrix,
    rotation_vector,
    transform_points,
)

PIVOT = np.array([3.0, -2.0, 45.0])  # the arms' workspace, in front of the lens (mm)


def unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def random_rigid(rng: np.random.Generator, spread_mm: float = 100.0) -> np.ndarray:
    return make_transform(Rotation.random(random_state=rng).as_matrix(), rng.uniform(-spread_mm, spread_mm, 3))


def angle_between(R1: np.ndarray, R2: np.ndarray) -> float:
    return float(Rotation.from_matrix(R1.T @ R2).magnitude())


# Angles from exact zero through the small-angle branch up to 3 rad.
ANGLES = [0.0, 1e-14, 1e-10, 1e-7, 1e-4, 0.3, 1.5, 3.0]
# Near pi, rotation_vector loses digits: see test_rotation_vector_near_pi.
NEAR_PI_GAPS = [0.0, 1e-9, 5e-7, 1.1e-6, 2e-6, 1e-5, 1e-3]


@pytest.mark.parametrize("angle", ANGLES)
def test_rotation_matrix_matches_scipy(angle: float) -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        rotvec = unit(rng) * angle
        assert_allclose(rotation_matrix(rotvec), Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-15)


def test_rotation_matrix_is_a_rotation() -> None:
    R = rotation_matrix(np.array([0.3, -1.2, 2.0]))
    assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert math.isclose(np.linalg.det(R), 1.0, abs_tol=1e-15)


def test_rotation_matrix_accepts_lists() -> None:
    assert_allclose(rotation_matrix([0.0, 0.0, math.pi / 2]), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)


@pytest.mark.parametrize("angle", ANGLES)
def test_rotation_vector_inverts_rotation_matrix(angle: float) -> None:
    rng = np.random.default_rng(1)
    for _ in range(50):
        rotvec = unit(rng) * angle
        R = Rotation.from_rotvec(rotvec).as_matrix()
        got = rotation_vector(R)
        assert math.isclose(np.linalg.norm(got), angle, abs_tol=1e-9)
        assert angle_between(rotation_matrix(got), R) < 1e-9
        assert_allclose(got, Rotation.from_matrix(R).as_rotvec(), atol=1e-9)


@pytest.mark.parametrize("gap", NEAR_PI_GAPS)
def test_rotation_vector_near_pi(gap: float) -> None:
    """Near pi, arccos((tr R - 1) / 2) carries an error of ~eps / gap and sin(theta) ~ gap,
    so the vector's length is off by up to 3e-3 rad (at gap ~1e-6). atan2(|w| / 2,
    (tr R - 1) / 2) with the axis from the symmetric part (sign from w) is exact to ~1e-15.
    At pi itself w and -w are the same rotation, hence the comparison of rotations."""
    rng = np.random.default_rng(2)
    worst = 0.0
    for _ in range(300):
        R = rotation_matrix(unit(rng) * (math.pi - gap))
        worst = max(worst, angle_between(rotation_matrix(rotation_vector(R)), R))
    assert worst < 1e-9


def test_transforms_compose_and_invert() -> None:
    rng = np.random.default_rng(3)
    T = random_rigid(rng)
    assert_allclose(invert_transform(T), np.linalg.inv(T), atol=1e-12)
    p = rng.uniform(-10, 10, (7, 3))
    homogeneous = (T @ np.c_[p, np.ones(7)].T).T[:, :3]
    assert_allclose(transform_points(T, p), homogeneous, atol=1e-12)
    assert_allclose(transform_points(invert_transform(T), transform_points(T, p)), p, atol=1e-12)


def test_camera_correction_keeps_the_pivot_under_pure_rotation() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        rotvec = unit(rng) * rng.uniform(0.0, math.radians(30.0))
        C = camera_correction(rotvec, np.zeros(3), PIVOT)
        assert_allclose(C[:3, :3], Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-14)
        assert_allclose(transform_points(C, PIVOT[None]), PIVOT[None], atol=1e-12)
        # A point off the pivot turns about it: its distance to the pivot is kept.
        q = PIVOT + rng.uniform(-20, 20, 3)
        moved = transform_points(C, q[None])[0]
        assert math.isclose(np.linalg.norm(moved - PIVOT), np.linalg.norm(q - PIVOT))


def test_camera_correction_translation_moves_the_pivot() -> None:
    t = np.array([1.5, -0.5, 4.0])
    C = camera_correction(np.array([0.1, 0.2, -0.1]), t, PIVOT)
    assert_allclose(transform_points(C, PIVOT[None])[0], PIVOT + t, atol=1e-12)


def test_correction_between_inverts_camera_correction() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        T_from = random_rigid(rng)
        rotvec = unit(rng) * rng.uniform(0.0, math.radians(60.0))
        t = rng.uniform(-15.0, 15.0, 3)
        T_to = camera_correction(rotvec, t, PIVOT) @ T_from
        got_rotvec, got_t = correction_between(T_from, T_to, PIVOT)
        assert_allclose(got_rotvec, rotvec, atol=1e-10)
        assert_allclose(got_t, t, atol=1e-9)


def test_correction_between_equal_transforms_is_zero() -> None:
    T = random_rigid(np.random.default_rng(6))
    rotvec, t = correction_between(T, T, PIVOT)
    assert_allclose(rotvec, 0.0, atol=1e-12)
    assert_allclose(t, 0.0, atol=1e-12)


def test_pose_error_is_zero_for_equal_transforms() -> None:
    T = random_rigid(np.random.default_rng(7))
    rot_deg, trans_mm = pose_error(T, T, PIVOT)
    assert rot_deg == pytest.approx(0.0, abs=1e-9)
    assert trans_mm == pytest.approx(0.0, abs=1e-9)


def test_pose_error_measures_angle_and_pivot_displacement() -> None:
    rng = np.random.default_rng(8)
    for _ in range(20):
        T_true = random_rigid(rng)
        angle = rng.uniform(0.0, math.radians(40.0))
        T_est = camera_correction(unit(rng) * angle, rng.uniform(-10, 10, 3), PIVOT) @ T_true
        rot_deg, trans_mm = pose_error(T_est, T_true, PIVOT)
        # The angle of the relative rotation, and how far the estimate moves the robot
        # point that the true transform puts at the pivot.
        assert rot_deg == pytest.approx(math.degrees(angle_between(T_est[:3, :3], T_true[:3, :3])))
        p_robot = transform_points(invert_transform(T_true), PIVOT[None])
        moved = transform_points(T_est, p_robot)[0]
        assert trans_mm == pytest.approx(float(np.linalg.norm(moved - PIVOT)), abs=1e-9)


def test_pose_error_does_not_depend_on_the_robot_origin() -> None:
    """Re-expressing the robot frame with its origin far away changes T_cam_robot's
    translation, not what the image sees, nor the reported error."""
    rng = np.random.default_rng(9)
    T_true = random_rigid(rng)
    T_est = camera_correction(np.array([0.02, -0.05, 0.01]), np.array([1.0, 2.0, -0.5]), PIVOT) @ T_true
    reference = pose_error(T_est, T_true, PIVOT)
    for distance in [10.0, 1e3, 1e5]:
        T_robot_robot2 = make_transform(Rotation.random(random_state=rng).as_matrix(), distance * unit(rng))
        moved = pose_error(T_est @ T_robot_robot2, T_true @ T_robot_robot2, PIVOT)
        assert moved == pytest.approx(reference, rel=1e-9, abs=1e-9 * distance)
    # The same rotation error about the robot origin instead would be read as a translation
    # error growing with the origin's distance: the pivot is what keeps them apart.
    assert reference[1] == pytest.approx(math.sqrt(1.0 + 4.0 + 0.25))


def test_geometry_is_deterministic() -> None:
    rotvec = np.array([0.3, -0.2, 0.9])
    assert np.array_equal(rotation_matrix(rotvec), rotation_matrix(rotvec.copy()))
    T = camera_correction(rotvec, np.ones(3), PIVOT)
    assert np.array_equal(correction_between(np.eye(4), T, PIVOT)[0], correction_between(np.eye(4), T, PIVOT)[0])

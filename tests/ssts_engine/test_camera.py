"""The lens: grid maps against the forward distortion formula written out here, and masks on
the raw grid of a strong wide-angle lens against a per-pixel projection through it."""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ssts_engine.arms import ArmLabeller
from ssts_engine.calibration import CalibrationFrame, Problem
from ssts_engine.camera import (
    OUTSIDE,
    distort_normalised,
    lens_maps,
    mask_to_raw,
    monotonic_radius,
    project_points_distorted,
    undistort_normalised,
)
from ssts_engine.field_of_view import FieldOfView
from ssts_engine.geometry import make_transform
from ssts_engine.kinematics import ArmJoints
from ssts_engine.render import tubes_for_frame
from ssts_engine.surgery import Arm, Camera, JointNames, SearchBounds, Surgery

from .lens_reference import forward_det, forward_px, reference_masks, turn

# A colon-like lens that stays one-to-one over the frame, a pincushion, and two wide-angle
# lenses whose polynomial turns back inside the frame's corners (k1 -0.35).
COLON = (-0.28, 0.09, 0.0012, -0.0008, 0.0)
PINCUSHION = (0.12, 0.02, -0.001, 0.0015, 0.0)
WIDE = (-0.35, 0.03, 0.0, 0.0, 0.0)
WIDE_TANGENTIAL = (-0.35, 0.05, 0.0015, -0.001, -0.004)


def _camera(distortion: tuple[float, float, float, float, float]) -> Camera:
    return Camera(width=760, height=570, fx=561.3, fy=560.8, cx=384.1, cy=282.2, distortion=distortion)


def _raw_grid(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    return np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))


# ----------------------------------------------------------------------------- the grid maps


@pytest.mark.parametrize("distortion", [COLON, PINCUSHION, WIDE, WIDE_TANGENTIAL])
def test_raw_pixels_map_to_rays_that_the_forward_model_sends_back_to_them(distortion: tuple[float, ...]) -> None:
    cam = _camera(distortion)  # type: ignore[arg-type]
    maps = lens_maps(cam)
    assert maps is not None
    grid = maps.undistorted
    mx, my = maps.undistorted_to_raw
    assert mx.shape == my.shape == maps.raw_valid.shape == (cam.height, cam.width)
    valid = maps.raw_valid
    # Back to the pinhole pixel of the undistorted grid, then forward through the lens.
    u = mx.astype(np.float64) - (grid.cx - cam.cx)
    v = my.astype(np.float64) - (grid.cy - cam.cy)
    fu, fv = forward_px(cam, u, v)
    xs, ys = _raw_grid(cam)
    error = np.hypot(fu - xs, fv - ys)[valid]
    # float32 tables hold about 1e-4 px at these coordinates.
    assert error.max() < 2e-3, f"max error {error.max():.4f} px"
    assert np.all(mx[~valid] == OUTSIDE) and np.all(my[~valid] == OUTSIDE)
    if math.isinf(turn(distortion)[0]):
        # One-to-one over the frame: every raw pixel, the four corners included, has its ray.
        assert valid.all()
        # ... and the padded grid holds them all.
        assert mx.min() >= 0 and my.min() >= 0 and mx.max() <= grid.width - 1 and my.max() <= grid.height - 1


@pytest.mark.parametrize("distortion", [WIDE, WIDE_TANGENTIAL])
def test_raw_pixels_beyond_the_lens_turn_are_invalid_not_wrapped(distortion: tuple[float, ...]) -> None:
    cam = _camera(distortion)  # type: ignore[arg-type]
    maps = lens_maps(cam)
    assert maps is not None
    r_turn, rd_turn = turn(distortion)
    xs, ys = _raw_grid(cam)
    rd = np.hypot((xs - cam.cx) / cam.fx, (ys - cam.cy) / cam.fy)
    # A band of 2 px about the radial turn is left out, widened by as far as the tangential
    # terms (at most 3 (|p1| + |p2|) r^2) can move it.
    band = 2.0 / cam.fx + 3.0 * (abs(distortion[2]) + abs(distortion[3])) * r_turn**2
    inside, beyond = rd < rd_turn - band, rd > rd_turn + band
    assert beyond.sum() > 0.05 * rd.size  # the corners are beyond it
    assert maps.raw_valid[inside].all()
    assert not maps.raw_valid[beyond].any()
    # A mask covering the whole undistorted grid covers exactly the valid raw pixels.
    full = np.ones((maps.undistorted.height, maps.undistorted.width), np.uint8)
    assert np.array_equal(mask_to_raw(full, maps) != 0, maps.raw_valid)


@pytest.mark.parametrize("distortion", [COLON, WIDE_TANGENTIAL])
def test_undistorted_pixels_sample_the_raw_frame_where_the_forward_model_says(distortion: tuple[float, ...]) -> None:
    cam = _camera(distortion)  # type: ignore[arg-type]
    maps = lens_maps(cam)
    assert maps is not None
    grid = maps.undistorted
    m1, m2 = maps.raw_to_undistorted
    assert m1.shape == m2.shape == (grid.height, grid.width)
    gx, gy = np.meshgrid(np.arange(grid.width, dtype=np.float64), np.arange(grid.height, dtype=np.float64))
    u, v = gx - (grid.cx - cam.cx), gy - (grid.cy - cam.cy)
    fu, fv = forward_px(cam, u, v)
    # Where the model is one-to-one: inside the radial turn, orientation kept.
    det = forward_det(cam, u, v)
    r_turn, _ = turn(distortion)
    ru = np.hypot((gx - grid.cx) / grid.fx, (gy - grid.cy) / grid.fy)
    one_to_one = (ru < r_turn - 1e-3) & (det > 1e-3)
    error = np.hypot(m1 - fu, m2 - fv)[one_to_one]
    assert error.max() < 2e-3, f"max error {error.max():.4f} px"
    # Beyond the turn the forward model folds back into the frame: those pixels see nothing.
    folded = (ru > r_turn + 1e-3) | (det < -1e-3)
    if folded.any():
        lands_inside = (fu >= 0) & (fu <= cam.width - 1) & (fv >= 0) & (fv <= cam.height - 1)
        assert (folded & lands_inside).any()  # what a wrapped map would sample
        assert np.all(m1[folded] == OUTSIDE) and np.all(m2[folded] == OUTSIDE)


def test_monotonic_radius_is_where_the_radial_polynomial_turns() -> None:
    for distortion in (WIDE, WIDE_TANGENTIAL, (-0.2, 0.0, 0.0, 0.0, 0.0), (-0.1, 0.01, 0.0, 0.0, -0.02)):
        r_turn, _ = turn(distortion)
        assert monotonic_radius(distortion) == pytest.approx(r_turn, abs=2e-5)
    assert monotonic_radius(COLON) == math.inf
    assert monotonic_radius(PINCUSHION) == math.inf
    assert monotonic_radius((0.0, 0.0, 0.0, 0.0, 0.0)) == math.inf


def test_inverse_and_forward_normalised_models() -> None:
    rng = np.random.default_rng(0)
    xy_u = rng.uniform(-0.9, 0.9, (500, 2))
    xy_u = xy_u[np.hypot(xy_u[:, 0], xy_u[:, 1]) < 0.95 * monotonic_radius(WIDE_TANGENTIAL)]
    xy_d = distort_normalised(xy_u, WIDE_TANGENTIAL)
    assert xy_d.shape == xy_u.shape
    back, valid = undistort_normalised(xy_d, WIDE_TANGENTIAL)
    assert valid.all() and back.shape == xy_u.shape
    assert np.abs(back - xy_u).max() < 1e-9
    # Non-finite input and points beyond the turn have no ray: NaN, and flagged.
    odd = np.array([[np.nan, 0.0], [0.75, 0.0], [0.0, 0.0]])
    out, ok = undistort_normalised(odd, WIDE)
    assert ok.tolist() == [False, False, True]
    assert np.isnan(out[:2]).all() and np.array_equal(out[2], [0.0, 0.0])
    # Deterministic, and the same maps come back for the same camera.
    again, _ = undistort_normalised(xy_d, WIDE_TANGENTIAL)
    assert np.array_equal(again, back)
    assert lens_maps(_camera(COLON)) is lens_maps(_camera(COLON))
    assert lens_maps(_camera((0.0, 0.0, 0.0, 0.0, 0.0))) is None


def test_points_project_through_the_lens_and_beyond_the_turn_are_unseen() -> None:
    cam = _camera(WIDE_TANGENTIAL)
    p_cam = np.array([[0.0, 0.0, 30.0], [10.0, -6.0, 25.0], [40.0, 0.0, 30.0], [1.0, 1.0, -5.0]])
    pix, seen = project_points_distorted(cam, p_cam)
    assert pix.shape == (4, 2)
    assert seen.tolist() == [True, True, False, False]
    u = cam.fx * p_cam[:2, 0] / p_cam[:2, 2] + cam.cx
    v = cam.fy * p_cam[:2, 1] / p_cam[:2, 2] + cam.cy
    fu, fv = forward_px(cam, u, v)
    assert np.allclose(pix[:2], np.stack([fu, fv], axis=1), atol=1e-9)


# ----------------------------------------------------------------------------- masks on the raw grid


def _arm(name: str, exit_mm: tuple[float, float, float], direction: tuple[float, float, float]) -> Arm:
    """An arm leaving `exit_mm` (camera frame) along `direction`."""
    R, _ = Rotation.align_vectors([direction], [[0.0, 0.0, 1.0]])
    return Arm(
        name=name,
        T_robot_arm=make_transform(R.as_matrix(), np.array(exit_mm)),
        diameter_mm=3.2,
        bending_length_mm=16.0,
        tip_length_mm=6.0,
        joints=JointNames(f"{name}.r", f"{name}.i", f"{name}.b"),
    )


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else np.count_nonzero(a & b) / union


@pytest.mark.slow
@pytest.mark.parametrize("distortion", [WIDE_TANGENTIAL, (-0.35, 0.12, 0.001, 0.001, -0.01)])
def test_labels_and_arm_maps_are_the_projection_through_a_strong_barrel_lens(distortion: tuple[float, ...]) -> None:
    cam = _camera(distortion)  # type: ignore[arg-type]
    # The robot frame is the camera's. Both arms enter at the bottom and run out through the
    # upper corners: across the image circle where the lens turns back, beyond the frame where not.
    arms = (_arm("a", (3.0, 7.0, 8.0), (1.25, -1.645, 1.0)), _arm("b", (-3.0, 7.0, 8.0), (-1.31, -1.66, 1.0)))
    joints = (ArmJoints(0.0, 40.0, 0.0), ArmJoints(math.radians(90.0), 40.0, math.radians(-12.0)))
    surgery = Surgery(name="wide", camera=cam, arms=arms, T_cam_robot_guess=np.eye(4), search_bounds=SearchBounds())
    tubes = tubes_for_frame(arms, joints)
    reference, seen = reference_masks(cam, tubes)
    union = reference[0] | reference[1]
    corners = np.zeros_like(union)
    corners[:80, :110] = corners[:80, -110:] = corners[-80:, -110:] = True
    maps = lens_maps(cam)
    assert maps is not None
    # The rim of the lens' view: pixels there are only partly in it.
    rim = seen & ~cv2.erode(seen.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    # The arms reach the corners and leave the view: across the image circle's rim where the
    # lens turns back, through the frame's top corners where not.
    assert np.count_nonzero(union & corners) > 500
    if not seen.all():
        assert all(np.count_nonzero(r & rim) > 20 for r in reference)
    else:
        assert union[0, :110].any() and union[0, -110:].any()

    frame = CalibrationFrame(index=0, image=np.zeros((cam.height, cam.width, 3), np.uint8), joints=joints)
    labels = Problem(surgery, [frame]).labels(np.eye(4))[0] != 0
    assert not labels[~maps.raw_valid].any()
    assert _iou(labels, union) >= 0.99, f"IoU {_iou(labels, union):.4f}"
    # In the corners, away from the rim (the tests above check where it lies).
    assert _iou(labels & corners & ~rim, union & corners & ~rim) >= 0.98

    per_arm = ArmLabeller(surgery, np.eye(4)).label(union.astype(np.uint8), joints)
    for i, ref in enumerate(reference):
        assert _iou(per_arm == i + 1, ref) >= 0.99, f"arm {i}: IoU {_iou(per_arm == i + 1, ref):.4f}"


@pytest.mark.slow
@pytest.mark.parametrize("distortion", [WIDE_TANGENTIAL, (-0.35, 0.12, 0.001, 0.001, -0.01)])
def test_labels_through_a_strong_lens_keep_to_a_described_field_of_view(distortion: tuple[float, ...]) -> None:
    """The same arms under an image circle that cuts them: the labels are the per-pixel
    projection through the lens, kept to the circle, and nothing beyond it."""
    circle = FieldOfView("circle", centre_px=(381.0, 286.0), radius_px=290.0)
    cam = replace(_camera(distortion), field_of_view=circle)  # type: ignore[arg-type]
    arms = (_arm("a", (3.0, 7.0, 8.0), (1.25, -1.645, 1.0)), _arm("b", (-3.0, 7.0, 8.0), (-1.31, -1.66, 1.0)))
    joints = (ArmJoints(0.0, 40.0, 0.0), ArmJoints(math.radians(90.0), 40.0, math.radians(-12.0)))
    surgery = Surgery(name="fibre", camera=cam, arms=arms, T_cam_robot_guess=np.eye(4), search_bounds=SearchBounds())
    reference, _ = reference_masks(cam, tubes_for_frame(arms, joints))
    inside = circle.mask(cam.width, cam.height)
    expected = (reference[0] | reference[1]) & inside
    # The arms cross the circle: a good part of each lies beyond it.
    assert all(np.count_nonzero(r & ~inside) > 2000 for r in reference)
    frame = CalibrationFrame(index=0, image=np.zeros((cam.height, cam.width, 3), np.uint8), joints=joints)
    problem = Problem(surgery, [frame])
    assert problem.surgery.camera.field_of_view == circle  # the described one, not a detected one
    labels = problem.labels(np.eye(4))[0] != 0
    assert not labels[~inside].any()
    assert _iou(labels, expected) >= 0.99, f"IoU {_iou(labels, expected):.4f}"

"""Tool-likelihood maps and the probe score that the robust search runs on."""

import numpy as np
import pytest

from ssts_engine.calibration._maps import (
    SampledMapScore,
    colour_bins,
    colour_model,
    greyness_map,
    likelihood_from_model,
    motion_maps,
    shows_any,
)
from ssts_engine.geometry import camera_correction, make_transform, rotation_matrix
from ssts_engine.kinematics import ArmJoints
from ssts_engine.render import rasterize_tubes, tubes_for_frame
from ssts_engine.surgery import Arm, Camera, JointNames

CAMERA = Camera(width=380, height=285, fx=280.0, fy=280.0, cx=191.0, cy=140.0)
ARM = Arm("left", make_transform(rotation_matrix(np.radians([-8.0, 6.0, 0.0])), np.array([-7.0, 5.0, 25.0])),
          3.2, 16.0, 6.0, JointNames("r", "i", "b"))
T_TRUE = np.eye(4)  # the robot frame is the camera frame here


def _scene(joints: list[ArmJoints]) -> tuple[list, list[np.ndarray]]:
    tubes = [tubes_for_frame([ARM], [q]) for q in joints]
    maps = [rasterize_tubes(t, CAMERA, T_TRUE).astype(np.float32) for t in tubes]
    return tubes, maps


JOINTS = [ArmJoints(0.4 * k - 1.0, 12.0 + 3 * k, 0.3 * k - 0.6) for k in range(5)]


def test_greyness_is_high_on_metal_low_on_tissue_neutral_in_the_dark():
    # Chroma is relative to the frame's median, which tissue dominates in surgery.
    image = np.zeros((10, 40, 3), np.uint8)
    image[:, :24] = (180, 60, 50)  # tissue: saturated red
    image[:, 24:32] = (150, 150, 152)  # instrument: grey
    image[:, 32:] = (5, 3, 3)  # dark
    g = greyness_map(image)
    assert g[:, :24].max() < 0.1
    assert g[:, 24:32].min() > 0.9
    assert np.allclose(g[:, 32:], 0.5, atol=0.05)


def test_colour_model_separates_the_classes_it_was_given():
    rng = np.random.default_rng(0)
    grey = np.clip(rng.normal(150, 8, (40, 40, 3)), 0, 255).astype(np.uint8)
    red = np.clip(rng.normal((170, 60, 50), 8, (40, 40, 3)), 0, 255).astype(np.uint8)
    image = np.concatenate([grey, red], axis=1)
    fg = np.zeros((40, 80), bool)
    fg[:, :40] = True
    bins = colour_bins(image)
    llr = colour_model([bins], [fg], [~fg])
    p = likelihood_from_model(bins, llr)
    assert p[:, :40].mean() > 0.9 and p[:, 40:].mean() < 0.1
    assert llr.min() >= -4.0 and llr.max() <= 4.0


def test_edge_score_is_highest_at_the_pose_that_drew_the_map():
    tubes, maps = _scene(JOINTS)
    score = SampledMapScore(maps, CAMERA, tubes, ring_px=8, edge_px=3)
    at_truth = score(T_TRUE)
    assert at_truth > 0.8  # probes just inside are on the tool, just outside are not
    for shift in ([1.0, 0, 0], [0, 1.0, 0], [0, 0, 4.0]):
        moved = camera_correction(np.zeros(3), np.array(shift), np.array([0, 0, 30.0]))
        assert score(moved) < at_truth - 0.1, shift


def test_region_score_has_a_wider_basin_than_the_edge_score():
    tubes, maps = _scene(JOINTS)
    region = SampledMapScore(maps, CAMERA, tubes, ring_px=8)
    edge = SampledMapScore(maps, CAMERA, tubes, ring_px=8, edge_px=3)
    moved = camera_correction(np.zeros(3), np.array([1.5, 0, 0]), np.array([0, 0, 30.0]))
    assert region(moved) / region(T_TRUE) > edge(moved) / edge(T_TRUE)


def test_a_pose_that_hides_the_arms_scores_zero_not_nan():
    tubes, maps = _scene(JOINTS)
    score = SampledMapScore(maps, CAMERA, tubes, ring_px=8, edge_px=3)
    behind = make_transform(np.diag([1.0, -1.0, -1.0]), np.zeros(3))
    aside = camera_correction(np.zeros(3), np.array([500.0, 0, 0]), np.zeros(3))
    for T in (behind, aside):
        frame_scores = score.frame_scores(T)
        assert np.all(frame_scores == 0.0)


def test_frames_partly_out_of_view_are_weighted_by_what_is_visible():
    tubes, maps = _scene(JOINTS)
    score = SampledMapScore(maps, CAMERA, tubes, ring_px=8, edge_px=3)
    full = score.frame_scores(T_TRUE)
    cropped_camera = Camera(width=190, height=285, fx=280.0, fy=280.0, cx=191.0, cy=140.0)
    half = SampledMapScore([m[:, :190] for m in maps], cropped_camera, tubes, ring_px=8, edge_px=3)
    assert np.all(half.frame_scores(T_TRUE) <= full + 1e-9)
    assert half(T_TRUE) < score(T_TRUE)


@pytest.mark.parametrize("edge_px", [None, 3.0])
def test_score_is_deterministic_and_bounded(edge_px):
    tubes, maps = _scene(JOINTS)
    score = SampledMapScore(maps, CAMERA, tubes, ring_px=8, edge_px=edge_px)
    rng = np.random.default_rng(1)
    for _ in range(20):
        T = camera_correction(rng.normal(0, 0.1, 3), rng.normal(0, 5, 3), np.array([0, 0, 30.0]))
        v = score(T)
        assert -1.0 <= v <= 1.0 and v == score(T)


def test_motion_maps_light_up_what_moves_and_leave_the_static_scene_dark():
    rng = np.random.default_rng(0)
    background = rng.integers(60, 200, (60, 80, 3)).astype(np.uint8)  # textured, static
    frames = []
    for k in range(5):
        f = background.copy()
        f[20:30, 10 + 12 * k: 20 + 12 * k] = (128, 128, 128)  # a grey block moving right
        frames.append(f)
    maps = motion_maps(frames)
    assert len(maps) == 5 and all(m.shape == (60, 80) and m.dtype == np.float32 for m in maps)
    block = maps[2][21:29, 35:43]
    assert block.mean() > 0.5
    assert maps[2][40:, :].mean() < 0.05, "the static background stays dark"


def test_motion_maps_of_too_few_frames_are_zero():
    frames = [np.full((8, 8, 3), v, np.uint8) for v in (10, 200)]
    assert all(not m.any() for m in motion_maps(frames))


def test_channel_exits_beside_the_lens_are_out_of_view():
    beside = np.array([[-7.1, 4.8, 1.6]])  # as on a STRAS-like endoscope: 7 mm off axis, 1.6 mm ahead
    ahead = np.array([[0.0, 0.0, 30.0]])
    behind = np.array([[0.0, 0.0, -30.0]])
    assert not shows_any(np.eye(4), beside, CAMERA)
    assert shows_any(np.eye(4), ahead, CAMERA)
    assert not shows_any(np.eye(4), behind, CAMERA)
    assert shows_any(np.eye(4), np.concatenate([beside, ahead]), CAMERA)


def test_a_pose_that_shows_a_hidden_point_scores_the_minimum():
    tubes, maps = _scene(JOINTS)
    base = ARM.T_robot_arm[:3, 3][None, :]  # 25 mm ahead of the lens, in view
    free = SampledMapScore(maps, CAMERA, tubes, ring_px=4.0)
    constrained = SampledMapScore(maps, CAMERA, tubes, ring_px=4.0, hidden_points_robot=base)
    assert free(T_TRUE) > 0.5
    assert constrained(T_TRUE) == -1.0

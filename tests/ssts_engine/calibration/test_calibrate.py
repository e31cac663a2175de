"""Calibration on generated surgeries: it must find the true pose without labels."""

from dataclasses import replace

import numpy as np
import pytest

from ssts_engine.calibration import (
    CalibrationConfig,
    CalibrationFrame,
    PaperCostConfig,
    Problem,
    SearchConfig,
    calibrate,
)
from ssts_engine.camera import mask_to_raw
from ssts_engine.errors import SstsError
from ssts_engine.geometry import make_transform, pose_error

from .conftest import Case, mean_iou

QUICK = CalibrationConfig(
    workers=1,
    search=SearchConfig(
        coarse_iterations=200, restarts=2, local_starts=2, local_evaluations=60, candidates=2,
        rounds=1,
    ),
    refine_evaluations=60,
)


@pytest.mark.slow
def test_robust_calibration_finds_the_true_pose(invivo_case: Case) -> None:
    case = invivo_case
    surgery = case.synth.surgery
    problem = Problem(surgery, case.frames)
    at_guess = mean_iou(problem.labels(surgery.T_cam_robot_guess), case.truth)
    at_truth = mean_iou(problem.labels(case.synth.T_cam_robot_true), case.truth)
    seen: list[str] = []
    result = calibrate(surgery, case.frames, CalibrationConfig(), progress=lambda p: seen.append(p.stage))
    found = mean_iou(result.labels, case.truth)
    rotation, translation = pose_error(result.T_cam_robot, case.synth.T_cam_robot_true, result.pivot_cam)
    assert at_guess < 0.3, "the generated guess should start far from the tool"
    assert found >= at_truth - 0.05
    # The model is inexact (as real arms are), so the pose with the best labels is not
    # exactly the true one; landing on the wrong arm or beside the tool is 14+ mm off.
    assert rotation < 8.0 and translation < 9.0
    assert {"coarse search", "fine search"} <= set(seen)
    assert result.frames == tuple(f.index for f in case.frames)
    assert set(result.labels) == set(result.frames)


@pytest.mark.slow
def test_same_seed_same_answer_other_seed_other_search(invivo_case: Case) -> None:
    surgery = invivo_case.synth.surgery
    frames = invivo_case.frames[:8]
    a = calibrate(surgery, frames, QUICK)
    b = calibrate(surgery, frames, QUICK)
    c = calibrate(surgery, frames, replace(QUICK, seed=1))
    assert np.array_equal(a.T_cam_robot, b.T_cam_robot)
    assert [t.score for t in a.trace] == [t.score for t in b.trace]
    assert [t.score for t in a.trace] != [t.score for t in c.trace]


@pytest.mark.slow
def test_workers_do_not_change_the_answer(invivo_case: Case) -> None:
    # One worker runs the frames' GrabCuts one after another on one thread, two share them
    # out as the scheduler likes: the answer, trace included, must not see the difference.
    surgery = invivo_case.synth.surgery
    frames = invivo_case.frames[:8]
    serial = calibrate(surgery, frames, QUICK)
    parallel = calibrate(surgery, frames, replace(QUICK, workers=2))
    assert np.array_equal(serial.T_cam_robot, parallel.T_cam_robot)
    assert [t.score for t in serial.trace] == [t.score for t in parallel.trace]


@pytest.mark.slow
def test_the_paper_search_is_deterministic_whatever_the_workers(invivo_case: Case) -> None:
    surgery = invivo_case.synth.surgery
    frames = invivo_case.frames[:6]
    config = CalibrationConfig(
        method="paper", iterations=4, refine=False, workers=1,
        paper_cost=PaperCostConfig(scale=0.5, grabcut_iterations=2),
    )
    serial = calibrate(surgery, frames, config)
    parallel = calibrate(surgery, frames, replace(config, workers=2))
    assert [t.score for t in serial.trace] == [t.score for t in parallel.trace]
    assert np.array_equal(serial.T_cam_robot, parallel.T_cam_robot)


def test_labels_lie_on_the_raw_grid_of_a_distorted_camera(colon_case: Case) -> None:
    case = colon_case
    surgery = case.synth.surgery
    assert surgery.camera.has_distortion
    problem = Problem(surgery, case.frames)
    T = case.synth.T_cam_robot_true
    raw_labels = problem.labels(T)
    undistorted = {f.index: problem.render(k, T) for k, f in enumerate(case.frames)}
    # The raw labels are the undistorted render remapped, and fit the raw frames' truth better.
    for f in case.frames:
        assert np.array_equal(raw_labels[f.index], mask_to_raw(undistorted[f.index], problem.lens))
    assert mean_iou(raw_labels, case.truth) >= mean_iou(problem.labels(T), case.truth) - 1e-9
    # On the raw grid the labels fit the truth better than the pinhole render cut to the frame.
    cam = surgery.camera
    pad_x, pad_y = (problem.camera.width - cam.width) // 2, (problem.camera.height - cam.height) // 2
    cut = {i: m[pad_y : pad_y + cam.height, pad_x : pad_x + cam.width] for i, m in undistorted.items()}
    assert mean_iou(raw_labels, case.truth) > mean_iou(cut, case.truth) + 0.02


def test_paper_method_runs_the_published_search(invivo_case: Case) -> None:
    surgery = invivo_case.synth.surgery
    frames = invivo_case.frames[:4]
    progress: list[int] = []
    config = CalibrationConfig(
        method="paper", iterations=3, refine=False, paper_cost=PaperCostConfig(scale=0.25, grabcut_iterations=1)
    )
    result = calibrate(surgery, frames, config, progress=lambda p: progress.append(p.iteration))
    assert len(result.trace) == 1 + 2 * 3
    assert result.trace[0].x == (0.0,) * 6, "the search starts from the guess"
    assert progress == [1, 2, 3]
    assert 0.0 <= result.score <= 1.0
    assert result.score == max(t.score for t in result.trace)
    assert result.evaluations == 7


def test_bad_frames_are_refused_with_what_to_fix(invivo_case: Case) -> None:
    surgery = invivo_case.synth.surgery
    frame = invivo_case.frames[0]
    with pytest.raises(SstsError, match="expected an RGB uint8 image of 570x760x3"):
        calibrate(surgery, [replace(frame, image=frame.image[:100])], QUICK)
    with pytest.raises(SstsError, match="joint values for 1 arm"):
        calibrate(surgery, [replace(frame, joints=frame.joints * 2)], QUICK)
    with pytest.raises(SstsError, match="at least one frame"):
        calibrate(surgery, [], QUICK)


def test_a_guess_that_puts_the_arms_behind_the_camera_is_refused(invivo_case: Case) -> None:
    surgery = invivo_case.synth.surgery
    flipped = make_transform(np.diag([1.0, -1.0, -1.0]), np.zeros(3)) @ surgery.T_cam_robot_guess
    frames: list[CalibrationFrame] = invivo_case.frames[:2]
    with pytest.raises(SstsError, match="no arm lies in front of the camera"):
        calibrate(replace(surgery, T_cam_robot_guess=flipped), frames, QUICK)

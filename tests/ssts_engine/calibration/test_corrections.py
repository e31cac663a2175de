"""Calibration anchored by labellers' corrections: one corrected frame brings T* to the truth
from guesses far outside the label-free search box, and a disagreeing one fails the verdict."""

import dataclasses
from dataclasses import replace

import cv2
import numpy as np
import pytest

from ssts_engine.calibration import (
    CalibrationConfig,
    CorrectionsConfig,
    Problem,
    SearchConfig,
    assess_calibration,
    calibrate,
)
from ssts_engine.calibration._corrections import Agreement, AnchorScore, agreement, corrected_views
from ssts_engine.calibration._quality import judge_with_corrections
from ssts_engine.camera import mask_to_raw, resized_view
from ssts_engine.corrections import CorrectedFrame
from ssts_engine.errors import SstsError
from ssts_engine.geometry import camera_correction
from ssts_engine.render.raster import Tube

from .conftest import Case, mean_iou

QUICK = CalibrationConfig(
    workers=1,
    search=SearchConfig(
        coarse_iterations=200, restarts=2, local_starts=2, local_evaluations=60, candidates=2,
        rounds=1,
    ),
    refine_evaluations=60,
)


def truth_labels(case: Case, index: int) -> np.ndarray:
    """Frame `index`'s ground truth as a labeller would send it: each tool pixel labelled
    with the arm (1, 2, ...) whose true silhouette lies nearest."""
    synth = case.synth
    problem = Problem(synth.surgery, case.frames[:1])
    distances = []
    for backbone in synth.true_backbones(index):
        drawn = mask_to_raw(problem.render(0, synth.T_cam_robot_true, tubes=[Tube.from_backbone(backbone)]),
                            problem.lens)
        distances.append(cv2.distanceTransform((drawn == 0).astype(np.uint8), cv2.DIST_L2, 5))
    _, tool = synth.frame(index)
    return np.where(tool > 0, np.argmin(np.stack(distances), axis=0) + 1, 0).astype(np.uint8)


def corrected(case: Case, index: int, labels: np.ndarray | None = None) -> CorrectedFrame:
    image, _ = case.synth.frame(index)
    return CorrectedFrame(index, image, case.synth.commanded_joints[index],
                          truth_labels(case, index) if labels is None else labels)


def guess_off(case: Case, degrees: float, mm: float) -> np.ndarray:
    """The true pose turned by `degrees` and moved by `mm` about the workspace."""
    axis = np.array([0.6, -0.5, 0.62])
    direction = np.array([-0.5, 0.7, 0.5])
    rotation = np.radians(degrees) * axis / np.linalg.norm(axis)
    shift = mm * direction / np.linalg.norm(direction)
    return np.asarray(camera_correction(rotation, shift, case.synth.pivot_cam) @ case.synth.T_cam_robot_true)


def test_the_config_stays_frozen_hashable_and_serialisable() -> None:
    config = CalibrationConfig(corrections=CorrectionsConfig(anchor_rotation_deg=40.0))
    assert hash(config) == hash(CalibrationConfig(corrections=CorrectionsConfig(anchor_rotation_deg=40.0)))
    assert dataclasses.asdict(config)["corrections"]["anchor_rotation_deg"] == 40.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.corrections.judge_weight = 2.0  # type: ignore[misc]


def test_the_anchor_score_scores_each_arm_against_its_own_mask(colon_case: Case) -> None:
    case = colon_case
    problem = Problem(case.synth.surgery, case.frames[:2])
    index = case.frames[0].index
    labels = truth_labels(case, index)
    assert set(np.unique(labels)) == {0, 1, 2}, "both arms in view"
    camera = problem.camera.scaled(0.25)

    def score(labels: np.ndarray, T: np.ndarray) -> float:
        views = corrected_views(problem, [corrected(case, index, labels)])
        return AnchorScore(views, camera, resized_view(problem.view, camera), 1.0)(T)

    T = case.synth.T_cam_robot_true
    at_truth = score(labels, T)
    swapped = np.where(labels > 0, 3 - labels, 0).astype(np.uint8)
    assert at_truth > 0.7
    assert score(swapped, T) < at_truth - 0.5, "the other arm's mask is no match"
    # Beside the masks the score still falls with the distance: the search has a slope to follow.
    beside = [score(labels, camera_correction(np.zeros(3), np.array([mm, 0.0, 0.0]), case.synth.pivot_cam) @ T)
              for mm in (10.0, 20.0, 30.0)]
    assert at_truth > beside[0] > beside[1] > beside[2]


def test_bad_corrections_are_refused_with_what_to_fix(colon_case: Case) -> None:
    case = colon_case
    surgery = case.synth.surgery
    frames = case.frames[:2]
    good = corrected(case, 0)
    small = CorrectedFrame(3, good.image[:100], good.joints, good.labels[:100])
    with pytest.raises(SstsError, match="corrected frame 3: expected an RGB uint8 image of 570x760x3"):
        calibrate(surgery, frames, QUICK, corrections=[small])
    with pytest.raises(SstsError, match=r"corrected frame 0: expected joint values for 2 arm\(s\), got 3"):
        calibrate(surgery, frames, QUICK, corrections=[replace(good, joints=good.joints + good.joints[:1])])
    with pytest.raises(SstsError, match="corrected frame 0 is given twice"):
        calibrate(surgery, frames, QUICK, corrections=[good, good])
    with pytest.raises(SstsError, match="corrected frame 3: expected an RGB uint8 image"):
        assess_calibration(surgery, frames, case.synth.T_cam_robot_true, corrections=[small])


@pytest.mark.slow
def test_one_corrected_frame_brings_tstar_to_the_truth_from_far_outside_the_box(colon_case: Case) -> None:
    case = colon_case
    frames = case.frames[::2]
    truth = {f.index: case.truth[f.index] for f in frames}
    # 25 deg and 25 mm off: beyond the label-free search box (15 deg, 15 mm about the guess).
    surgery = replace(case.synth.surgery, T_cam_robot_guess=guess_off(case, 25.0, 25.0))
    problem = Problem(surgery, frames)
    at_truth = mean_iou(problem.labels(case.synth.T_cam_robot_true), truth)
    label_free = calibrate(surgery, frames, QUICK)
    assert mean_iou(label_free.labels, truth) < at_truth - 0.3, "without corrections the truth is out of reach"
    assert label_free.corrections_used == () and label_free.correction_agreement is None

    # The corrected frame is not among the calibration frames.
    index = case.frames[1].index
    stages: list[str] = []
    result = calibrate(surgery, frames, QUICK, progress=lambda p: stages.append(p.stage),
                       corrections=[corrected(case, index)])
    assert mean_iou(result.labels, truth) >= at_truth - 0.05
    assert "anchor search" in stages
    assert any(t.stage.startswith("anchor-") for t in result.trace)
    assert result.corrections_used == (index,)
    assert result.correction_agreement is not None and result.correction_agreement > 0.75
    assert result.quality is not None and result.quality.verdict == "ok", result.quality
    assert "agrees with the labeller's masks" in result.quality.reasons[0]
    assert result.quality.checks["correction_agreement"] == pytest.approx(result.correction_agreement)
    document = result.to_document()
    assert document["corrections_used"] == [index]
    assert document["correction_agreement"] == pytest.approx(result.correction_agreement)
    # T*'s correction is still of the user's guess.
    assert np.allclose(problem.transform(result.x), result.T_cam_robot)


@pytest.mark.slow
def test_a_correction_that_disagrees_fails_the_verdict(colon_case: Case) -> None:
    case = colon_case
    frames = case.frames[::3]
    index = case.frames[1].index
    labels = truth_labels(case, index)
    T = case.synth.T_cam_robot_true
    agreeing = assess_calibration(case.synth.surgery, frames, T, corrections=[corrected(case, index, labels)])
    assert agreeing.verdict == "ok", agreeing
    shifted = np.roll(labels, (-180, 260), axis=(0, 1))  # the masks moved far from where the arms are
    q = assess_calibration(case.synth.surgery, frames, T, corrections=[corrected(case, index, shifted)])
    assert q.verdict == "failed", q
    assert f"disagrees with the labeller's masks on frame(s) {index}" in q.reasons[0]
    assert q.checks["correction_agreement"] < 0.2


def test_the_agreement_is_per_arm_on_the_raw_grid(colon_case: Case) -> None:
    case = colon_case
    problem = Problem(case.synth.surgery, case.frames[:2])
    index = case.frames[0].index
    views = corrected_views(problem, [corrected(case, index)])
    found = agreement(problem, views, case.synth.T_cam_robot_true)
    assert set(found.frames) == {index}
    assert len(found.frames[index]) == 2
    # The true pose's labels against the truth (the model is inexact: below 1, well above beside).
    assert min(found.frames[index]) > 0.7
    assert found.mean == pytest.approx(float(np.mean(found.frames[index])))


def test_the_verdict_follows_the_agreement_with_the_labellers_masks() -> None:
    colour = ("along only 20% of the drawn outlines does the colour change",)
    verdict, reasons = judge_with_corrections("failed", colour, Agreement({7: (0.9, 0.86)}))
    assert verdict == "ok" and "the corrections vouch for it" in reasons[0]
    assert reasons[1] == f"label-free evidence: {colour[0]}"
    verdict, reasons = judge_with_corrections("ok", (), Agreement({7: (0.1, 0.2), 9: (0.9, 0.9)}))
    assert verdict == "doubtful" and "disagrees with the labeller's masks on frame(s) 7 " in reasons[0]
    verdict, reasons = judge_with_corrections("ok", (), Agreement({7: (0.1, 0.2), 9: (0.3, 0.2)}))
    assert verdict == "failed" and "on frame(s) 7, 9 " in reasons[0]
    # Another pose agrees much better: the label-free evidence drew T* off the masks.
    verdict, reasons = judge_with_corrections("ok", (), Agreement({7: (0.7, 0.68)}), Agreement({7: (0.95, 0.93)}))
    assert verdict == "doubtful" and "than another pose's (0.94)" in reasons[0]
    verdict, _ = judge_with_corrections("ok", (), Agreement({7: (0.9, 0.88)}), Agreement({7: (0.95, 0.93)}))
    assert verdict == "ok"

"""The verdict on a calibration, from label-free evidence: ok at the truth, failed beside it."""

import numpy as np
import pytest

from ssts_engine.calibration import (
    CalibrationConfig,
    CalibrationQuality,
    JudgeConfig,
    Problem,
    SearchConfig,
    TraceEntry,
    _second_opinion,
    assess_calibration,
    calibrate,
)
from ssts_engine.calibration._quality import OK_COLOUR, ambiguity, assess_problem, judge, second_opinion, unseen_pixels
from ssts_engine.geometry import camera_correction, correction_between

from .conftest import Case, make_case, mean_iou

# The cases calibrate generated surgeries: slow.
slow = pytest.mark.slow


def _checks(colour: float) -> dict[str, float]:
    return {"colour_both_sides": colour, "outline_points": 1000.0, "unseen_share": 0.5}


def test_the_whole_share_of_colour_change_decides_with_each_arm_named() -> None:
    verdict, reasons = judge(_checks(0.35), {"left": 0.40, "right": 0.30})
    assert verdict == "doubtful" and len(reasons) == 1 and "by arm: left 40%, right 30%" in reasons[0]
    assert judge(_checks(0.20), {"left": 0.25, "right": 0.15})[0] == "failed"
    # One arm's low share alone is no reason: it separates no success from a failure (docs/calibration.md).
    assert judge(_checks(0.53), {"left": 0.36, "right": 0.70}) == ("ok", ())


@pytest.fixture(scope="module")
def dark_case() -> Case:
    """Black-sheathed tools under a fibre-like image circle with a black border (every third
    calibration frame)."""
    case = make_case("dark_tools")
    frames = case.frames[::3]
    return Case(case.synth, frames, {f.index: case.truth[f.index] for f in frames})


def beside(case: Case, translation_mm: tuple[float, float, float]) -> np.ndarray:
    """The true pose moved in the camera frame about the arms' workspace."""
    shift = camera_correction(np.zeros(3), np.array(translation_mm), case.synth.pivot_cam)
    return np.asarray(shift @ case.synth.T_cam_robot_true)


@slow
def test_ok_at_the_true_pose(dark_case: Case) -> None:
    q = assess_calibration(dark_case.synth.surgery, dark_case.frames, dark_case.synth.T_cam_robot_true)
    assert q.verdict == "ok", q
    assert q.reasons == ()
    assert set(q.frames) == {f.index for f in dark_case.frames}
    # Over half the true labels lie beyond the image circle (the arms come from outside it):
    # that alone is no reason to doubt them.
    assert q.checks["unseen_share"] > 0.4


@slow
@pytest.mark.parametrize("translation_mm", [(8.0, 8.0, 0.0), (-8.0, 8.0, 0.0)])
def test_failed_beside_the_tool_over_the_dark_border(dark_case: Case, translation_mm: tuple[float, ...]) -> None:
    T = beside(dark_case, translation_mm)  # type: ignore[arg-type]
    q = assess_calibration(dark_case.synth.surgery, dark_case.frames, T)
    assert q.verdict == "failed", q
    assert any("colour" in r and "beside the instruments" in r for r in q.reasons), q.reasons
    assert q.checks["unseen_share"] > 0.4  # drawn over the black border as much as the truth is
    truth = assess_calibration(dark_case.synth.surgery, dark_case.frames, dark_case.synth.T_cam_robot_true)
    assert q.checks["colour_both_sides"] < truth.checks["colour_both_sides"] / 4


@slow
def test_the_unseen_pixels_are_the_black_border(dark_case: Case) -> None:
    unseen = unseen_pixels([f.image for f in dark_case.frames])
    border = dark_case.synth.field_of_view == 0  # the generator's own field of view
    assert border.mean() > 0.3
    agree = np.count_nonzero(unseen & border) / np.count_nonzero(unseen | border)
    assert agree > 0.95


def correction_of(problem: Problem, T: np.ndarray) -> np.ndarray:
    """The correction of the guess that gives T, about the problem's pivot, as the search keeps it."""
    rotvec, translation = correction_between(problem.T_guess, T, problem.pivot)
    return np.concatenate([rotvec, translation])


def judged(problem: Problem, T: np.ndarray, score: float) -> TraceEntry:
    return TraceEntry("round0-judge", 0, tuple(correction_of(problem, T)), score, score)


@slow
def test_a_rival_pose_that_draws_something_else_is_found(dark_case: Case) -> None:
    problem = Problem(dark_case.synth.surgery, dark_case.frames)
    T_true = dark_case.synth.T_cam_robot_true

    def entry(T: np.ndarray, score: float) -> TraceEntry:
        return judged(problem, T, score)

    near = entry(beside(dark_case, (0.3, 0.0, 0.0)), 0.90)  # draws what T* draws
    far = entry(beside(dark_case, (0.0, 12.0, 0.0)), 0.88)  # draws something else
    gap_iou = ambiguity(problem, T_true, [entry(T_true, 0.91), near, far])
    assert gap_iou is not None
    gap, iou = gap_iou
    assert gap == pytest.approx(0.03) and iou < 0.5
    assert ambiguity(problem, T_true, [entry(T_true, 0.91), near]) == (1.0, 1.0)
    assert ambiguity(problem, T_true, []) is None


@slow
def test_calibrate_returns_its_verdict_and_the_same_every_time(dark_case: Case) -> None:
    quick = CalibrationConfig(
        workers=1,
        search=SearchConfig(
            coarse_iterations=100, restarts=2, local_starts=2, local_evaluations=40, candidates=2,
            rounds=1,
        ),
        refine_evaluations=40,
    )
    frames = dark_case.frames[:3]
    a = calibrate(dark_case.synth.surgery, frames, quick)
    b = calibrate(dark_case.synth.surgery, frames, quick)
    assert isinstance(a.quality, CalibrationQuality) and a.quality == b.quality
    assert "rival_gap" in a.quality.checks  # the robust search's judged poses were looked at
    again = assess_calibration(dark_case.synth.surgery, frames, a.T_cam_robot, a.trace, quick)
    assert again.checks == pytest.approx(a.quality.checks)
    doc = a.quality.to_dict()
    assert doc["verdict"] == a.quality.verdict and set(doc["frames"]) == {str(f.index) for f in frames}


@slow
def test_a_second_opinion_passes_over_a_best_judged_pose_beside_the_tool(dark_case: Case) -> None:
    problem = Problem(dark_case.synth.surgery, dark_case.frames)
    T_true = dark_case.synth.T_cam_robot_true
    wrong = beside(dark_case, (8.0, 8.0, 0.0))  # its outlines find little change of colour (above)
    x_wrong, x_true = correction_of(problem, wrong), correction_of(problem, T_true)
    trace = [judged(problem, wrong, 0.97), judged(problem, T_true, 0.95)]
    labels = problem.labels(wrong)
    quality = assess_problem(problem, labels, x_wrong, trace, CalibrationConfig())
    assert quality.verdict == "failed"
    own = quality.checks["colour_both_sides"]
    found = second_opinion(problem, x_wrong, own, trace, 0.05, 0.10)
    assert found is not None
    pose, score, share = found
    assert np.allclose(pose, x_true) and score == 0.95 and share >= max(OK_COLOUR, own + 0.10)
    # Beyond the margin the judge's preference stands.
    assert second_opinion(problem, x_wrong, own, [trace[0], judged(problem, T_true, 0.90)], 0.05, 0.10) is None
    # So it does where the other pose's outlines change colour less than T*'s, or not clearly more.
    truth = assess_problem(problem, problem.labels(T_true), x_true, trace, CalibrationConfig())
    assert second_opinion(problem, x_true, truth.checks["colour_both_sides"],
                          [judged(problem, T_true, 0.97), trace[0]], 0.05, 0.10) is None
    assert second_opinion(problem, x_wrong, own, trace, 0.05, share - own + 0.01) is None

    x, score, _, chosen_labels, chosen = _second_opinion(
        problem, CalibrationConfig(), trace, x_wrong, 0.97, 0.9, labels, quality
    )
    assert np.allclose(x, x_true) and score == 0.95
    assert chosen_labels.keys() == labels.keys()
    assert mean_iou(chosen_labels, dark_case.truth) > mean_iou(labels, dark_case.truth) + 0.2
    # T* now rests on the check the verdict reads: never ok, and the reason says what was passed over.
    assert chosen.verdict == "doubtful" and "best judged pose (score 0.970)" in chosen.reasons[0]
    assert chosen.checks["passed_over_score"] == 0.97
    off = CalibrationConfig(judge=JudgeConfig(second_opinion_margin=0.0))
    assert _second_opinion(problem, off, trace, x_wrong, 0.97, 0.9, labels, quality)[0] is x_wrong

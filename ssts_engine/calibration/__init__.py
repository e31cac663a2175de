"""Label-free hand-eye calibration: find T_cam_robot from frames and joint values alone."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..corrections import CorrectedFrame
from ..geometry import correction_between
from ..surgery import Surgery
from ._corrections import Agreement, agreement, corrected_views, find_anchor
from ._overview import contact_sheet
from ._paper import PaperCost, calibrate_paper
from ._problem import CalibrationFrame, Problem
from ._quality import CalibrationQuality, assess_problem, passed_over, second_opinion
from ._robust import calibrate_robust, hidden_points
from ._types import (
    CalibrationConfig,
    CalibrationProgress,
    CalibrationResult,
    CorrectionsConfig,
    JudgeConfig,
    MapsConfig,
    PaperCostConfig,
    ProgressCallback,
    SearchConfig,
    TraceEntry,
)

__all__ = [
    "Agreement",
    "CalibrationConfig",
    "CalibrationFrame",
    "CalibrationProgress",
    "CalibrationQuality",
    "CalibrationResult",
    "CorrectionsConfig",
    "JudgeConfig",
    "MapsConfig",
    "PaperCost",
    "PaperCostConfig",
    "Problem",
    "SearchConfig",
    "TraceEntry",
    "assess_calibration",
    "calibrate",
    "calibration_overview",
    "contact_sheet",
]


def calibrate(
    surgery: Surgery,
    frames: Sequence[CalibrationFrame],
    config: CalibrationConfig = CalibrationConfig(),
    progress: ProgressCallback | None = None,
    corrections: Sequence[CorrectedFrame] = (),
) -> CalibrationResult:
    """Find T* (robot frame -> camera frame) and the label masks of `frames` at T*.

    `corrections`: frames whose masks a labeller drew (among `frames` or not). They anchor
    the search, from guesses well beyond the label-free search box
    (`config.corrections`), and their agreement with T*'s projection joins the judge and the
    verdict. Without them the calibration is label-free.

    Raises:
        SstsError: a frame or a correction whose image is not of the camera's size, or whose
            joint values are not one per arm.
    """
    started = time.perf_counter()
    problem = Problem(surgery, frames)
    views = corrected_views(problem, corrections)
    trace: list[TraceEntry] = []
    evaluations = 0
    anchor: NDArray[np.float64] | None = None
    if views:
        anchor, evaluations = find_anchor(problem, views, config, hidden_points(problem, config), trace, progress)
        problem.centre_box_at(anchor)
    agrees = (lambda T: agreement(problem, views, T).mean) if views else None
    if config.method == "paper":
        x, score, search_trace, n = calibrate_paper(problem, config, progress, agrees)
        f1 = score if agrees is None else score - config.corrections.judge_weight * agrees(problem.transform(x))
    else:
        # The robust judge's score is F'1 (with shortcuts that keep its answer) plus the motion contrast.
        x, score, f1, search_trace, n = calibrate_robust(problem, config, progress, agrees, anchor)
    trace += search_trace
    evaluations += n
    T = problem.transform(x)
    labels = problem.labels(T)
    agreed = agreement(problem, views, T) if views else None
    anchored = agreement(problem, views, problem.transform(anchor)) if anchor is not None else None
    quality = assess_problem(problem, labels, x, trace, config, agreed, anchored)
    if config.method == "robust" and not views:  # with corrections, their agreement decides
        x, score, f1, labels, quality = _second_opinion(problem, config, trace, x, score, f1, labels, quality)
        T = problem.transform(x)
    return CalibrationResult(
        T_cam_robot=T,
        score=score,
        f1_prime=f1,
        method=config.method,
        frames=tuple(f.index for f in frames),
        x=x,
        pivot_cam=problem.pivot,
        trace=trace,
        labels=labels,
        elapsed_s=time.perf_counter() - started,
        evaluations=evaluations,
        quality=quality,
        field_of_view=problem.surgery.camera.field_of_view,
        corrections_used=tuple(v.index for v in views),
        correction_agreement=agreed.mean if agreed is not None else None,
    )


def _second_opinion(
    problem: Problem, config: CalibrationConfig, trace: Sequence[TraceEntry], x: NDArray[np.float64], score: float,
    f1: float, labels: dict[int, NDArray[np.uint8]], quality: CalibrationQuality,
) -> tuple[NDArray[np.float64], float, float, dict[int, NDArray[np.uint8]], CalibrationQuality]:
    """T* as the robust search chose it, or the judged pose within
    `config.judge.second_opinion_margin` of its score whose outlines change colour clearly more
    (`second_opinion_colour_step`); its score, F'1, labels and verdict."""
    margin, own = config.judge.second_opinion_margin, quality.checks["colour_both_sides"]
    found = (second_opinion(problem, x, own, trace, margin, config.judge.second_opinion_colour_step)
             if margin > 0 else None)
    if found is None:
        return x, score, f1, labels, quality
    chosen, chosen_score, share = found
    chosen_labels = problem.labels(problem.transform(chosen))
    assessed = assess_problem(problem, chosen_labels, chosen, trace, config)
    return (chosen, chosen_score, assessed.checks["f1_mean"], chosen_labels,
            passed_over(assessed, score, chosen_score, own, share))


def assess_calibration(
    surgery: Surgery,
    frames: Sequence[CalibrationFrame],
    T_cam_robot: NDArray[np.float64],
    trace: Sequence[TraceEntry] = (),
    config: CalibrationConfig = CalibrationConfig(),
    corrections: Sequence[CorrectedFrame] = (),
) -> CalibrationQuality:
    """The verdict on a pose `T_cam_robot` of these frames (as `calibrate` gives it for T*);
    `trace` is the search's, for the ambiguity check (without it that check is left out);
    `corrections`, labellers' corrected frames, add their agreement with the pose's
    projection. `at_bounds` is measured in the box about the surgery's guess."""
    problem = Problem(surgery, frames)
    views = corrected_views(problem, corrections)
    rotvec, translation = correction_between(problem.T_guess, T_cam_robot, problem.pivot)
    agreed = agreement(problem, views, T_cam_robot) if views else None
    return assess_problem(problem, problem.labels(T_cam_robot), np.concatenate([rotvec, translation]), trace,
                          config, agreed)


def calibration_overview(
    surgery: Surgery, frames: Sequence[CalibrationFrame], result: CalibrationResult
) -> NDArray[np.uint8]:
    """The contact sheet (RGB) of a calibration: `frames` with the outlines at the surgery's
    guess and at T*, the verdict and its reasons, and each frame's figures."""
    at_guess = Problem(surgery, frames).labels(surgery.T_cam_robot_guess)
    images = {f.index: f.image for f in frames}
    return contact_sheet(images, at_guess, result.labels, result.quality)

"""Label-free hand-eye calibration: find T_cam_robot from frames and joint values alone."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..geometry import correction_between
from ..surgery import Surgery
from ._overview import contact_sheet
from ._paper import PaperCost, calibrate_paper
from ._problem import CalibrationFrame, Problem
from ._quality import CalibrationQuality, assess_problem
from ._robust import calibrate_robust
from ._types import (
    CalibrationConfig,
    CalibrationProgress,
    CalibrationResult,
    JudgeConfig,
    MapsConfig,
    PaperCostConfig,
    ProgressCallback,
    SearchConfig,
    TraceEntry,
)

__all__ = [
    "CalibrationConfig",
    "CalibrationFrame",
    "CalibrationProgress",
    "CalibrationQuality",
    "CalibrationResult",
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
) -> CalibrationResult:
    """Find T* (robot frame -> camera frame) and the label masks of `frames` at T*."""
    started = time.perf_counter()
    problem = Problem(surgery, frames)
    if config.method == "paper":
        x, score, trace, evaluations = calibrate_paper(problem, config, progress)
        f1 = score
    else:
        # The robust judge's score is F'1 (with shortcuts that keep its answer) plus the motion contrast.
        x, score, f1, trace, evaluations = calibrate_robust(problem, config, progress)
    T = problem.transform(x)
    labels = problem.labels(T)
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
        quality=assess_problem(problem, labels, x, trace, config),
        field_of_view=problem.surgery.camera.field_of_view,
    )


def assess_calibration(
    surgery: Surgery,
    frames: Sequence[CalibrationFrame],
    T_cam_robot: NDArray[np.float64],
    trace: Sequence[TraceEntry] = (),
    config: CalibrationConfig = CalibrationConfig(),
) -> CalibrationQuality:
    """The verdict on a pose `T_cam_robot` of these frames (as `calibrate` gives it for T*);
    `trace` is the search's, for the ambiguity check (without it that check is left out)."""
    problem = Problem(surgery, frames)
    rotvec, translation = correction_between(problem.T_guess, T_cam_robot, problem.pivot)
    return assess_problem(problem, problem.labels(T_cam_robot), np.concatenate([rotvec, translation]), trace, config)


def calibration_overview(
    surgery: Surgery, frames: Sequence[CalibrationFrame], result: CalibrationResult
) -> NDArray[np.uint8]:
    """The contact sheet (RGB) of a calibration: `frames` with the outlines at the surgery's
    guess and at T*, the verdict and its reasons, and each frame's figures."""
    at_guess = Problem(surgery, frames).labels(surgery.T_cam_robot_guess)
    images = {f.index: f.image for f in frames}
    return contact_sheet(images, at_guess, result.labels, result.quality)

"""Label-free hand-eye calibration: find T_cam_robot from frames and joint values alone."""

from __future__ import annotations

import time
from collections.abc import Sequence

from ..surgery import Surgery
from ._paper import PaperCost, calibrate_paper
from ._problem import CalibrationFrame, Problem
from ._robust import calibrate_robust
from ._types import (
    CalibrationConfig,
    CalibrationProgress,
    CalibrationResult,
    PaperCostConfig,
    ProgressCallback,
    TraceEntry,
)

__all__ = [
    "CalibrationConfig",
    "CalibrationFrame",
    "CalibrationProgress",
    "CalibrationResult",
    "PaperCost",
    "PaperCostConfig",
    "Problem",
    "TraceEntry",
    "calibrate",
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
    return CalibrationResult(
        T_cam_robot=T,
        score=score,
        f1_prime=f1,
        method=config.method,
        frames=tuple(f.index for f in frames),
        x=x,
        pivot_cam=problem.pivot,
        trace=trace,
        labels=problem.labels(T),
        elapsed_s=time.perf_counter() - started,
        evaluations=evaluations,
    )

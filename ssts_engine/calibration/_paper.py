"""The paper's calibration: mean GrabCut F'1 over the frames, stochastic branch-and-bound."""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..camera import resized_view
from ..grabcut_cost import GrabCutSettings, grabcut_score
from ..search import nelder_mead_refine, stochastic_branch_and_bound
from ._problem import Array, Problem, resize_image
from ._types import CalibrationConfig, CalibrationProgress, PaperCostConfig, ProgressCallback, TraceEntry


class PaperCost:
    """Mean F'1 of a pose over the frames; frames run on `workers` threads (GrabCut
    releases the GIL)."""

    def __init__(self, problem: Problem, config: PaperCostConfig, workers: int):
        self.problem = problem
        self.scale = config.scale
        self.camera = problem.camera.scaled(config.scale) if config.scale != 1.0 else problem.camera
        self.view = problem.view if config.scale == 1.0 else resized_view(problem.view, self.camera)
        self.settings = GrabCutSettings(iterations=config.grabcut_iterations, crop_margin_px=config.crop_margin_px)
        images = problem.full_scale_images_bgr
        self.images = images if config.scale == 1.0 else [resize_image(im, self.camera) for im in images]
        self.pool = ThreadPoolExecutor(max_workers=max(1, workers))
        self.evaluations = 0

    def frame_scores(self, T_cam_robot: Array) -> list[float]:
        def one(i: int) -> float:
            projection = self.problem.render(i, T_cam_robot, self.camera)
            return grabcut_score(self.images[i], projection, self.settings, self.scale, self.view).score

        return list(self.pool.map(one, range(len(self.images))))

    def __call__(self, x: Array) -> float:
        self.evaluations += 1
        return float(np.mean(self.frame_scores(self.problem.transform(x))))

    def close(self) -> None:
        self.pool.shutdown()


def calibrate_paper(
    problem: Problem, config: CalibrationConfig, progress: ProgressCallback | None,
    agreement: Callable[[Array], float] | None = None,
) -> tuple[Array, float, list[TraceEntry], int]:
    """T* (x), its score, the trace and the number of evaluations. `agreement` (of a pose
    with labellers' corrected masks, 0 to 1) joins the cost at
    `config.corrections.judge_weight`."""
    f1 = PaperCost(problem, config.paper_cost, config.workers)
    weight = config.corrections.judge_weight

    def cost(x: Array) -> float:
        value = f1(x)
        return value if agreement is None else value + weight * agreement(problem.transform(x))

    iterations = 300 if config.iterations is None else config.iterations
    rng = np.random.default_rng(config.seed)
    try:
        def report(it: int, best: float) -> None:
            if progress is not None:
                progress(CalibrationProgress("branch-and-bound", it, iterations, best))

        found = stochastic_branch_and_bound(
            cost, problem.lower, problem.upper, iterations, rng, start=problem.centre, progress=report
        )
        trace = [TraceEntry("branch-and-bound", e.iteration, tuple(e.x), e.value, e.best) for e in found.trace]
        x, score = found.x, found.value
        if config.refine:
            step = 0.1 * (problem.upper - problem.lower)
            refined = nelder_mead_refine(
                cost, x, step, problem.lower, problem.upper, max_evaluations=config.refine_evaluations
            )
            trace.append(TraceEntry("refine", iterations + 1, tuple(refined.x), refined.value,
                                    max(score, refined.value)))
            if refined.value > score:
                x, score = refined.x, refined.value
            if progress is not None:
                progress(CalibrationProgress("refine", 1, 1, score))
        return x, score, trace, f1.evaluations
    finally:
        f1.close()

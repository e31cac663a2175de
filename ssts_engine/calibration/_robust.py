"""The default calibration: a staged search that is robust where the paper's recipe is not.

Each pose is scored on per-frame tool-likelihood maps computed once, by probes across and
just beyond the projected tubes (see `_maps.SampledMapScore`), so thousands of poses cost
seconds. Per round:

1. Global: stochastic branch-and-bound over the whole box, several restarts (one per core),
   half on the broad region contrast of blurred maps (wide basins), half on the sharp edge
   contrast (a projection thinner or wider than the tool gains nothing).
2. Local: Nelder-Mead on the edge contrast from each restart's best distinct poses.
3. Fine: the best distinct local poses are refined on the edge contrast at a higher
   resolution; the paper's GrabCut F'1 (with shortcuts that keep its answer) then judges
   between them. F'1 is a poor guide over the whole box, but among candidates that all
   lie on or beside the tool it separates near-ties that the maps cannot.

The first round's maps are label-free greyness (instruments are grey metal, tissue is
saturated); the next round searches the likelihood of the colour model that the best pose
so far implies (pixels inside its projections against a ring around them, pooled over all
frames), which no longer mistakes a grey patch of tissue or a highlight for the tool.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .._parallel import run_jobs
from ..camera import resized_view
from ..render.raster import Tube
from ..search import nelder_mead_refine
from ..surgery import Camera
from ._box_search import BoxResult, BoxSearch, distinct_best
from ._maps import (
    SampledMapScore,
    colour_bins,
    colour_model,
    greyness_map,
    likelihood_from_model,
    motion_maps,
    shows_any,
)
from ._paper import PaperCost
from ._problem import Array, Problem, resize_image
from ._types import CalibrationConfig, CalibrationProgress, ProgressCallback, TraceEntry

_RING_FULL_RES_PX = 16


@dataclass(frozen=True)
class _CoarseJob:
    maps: list[NDArray[np.float32]]
    camera: Camera
    tubes: list[list[Tube]]
    ring_px: float
    edge_px: float
    global_on_edges: bool
    blur_px: float
    hidden: Array | None
    view: NDArray[np.bool_] | None
    box: BoxSearch


def _run_coarse(job: _CoarseJob) -> BoxResult:
    """Global search on the broad region score (or the edge score), then local searches on the
    sharper edge score from its best distinct poses. Runs in a worker process."""
    blurred = [cv2.GaussianBlur(m, (0, 0), job.blur_px) for m in job.maps] if job.blur_px > 0 else job.maps
    region = SampledMapScore(blurred, job.camera, job.tubes, job.ring_px, hidden_points_robot=job.hidden,
                             view=job.view)
    edge = SampledMapScore(job.maps, job.camera, job.tubes, job.ring_px, edge_px=job.edge_px,
                           hidden_points_robot=job.hidden, view=job.view)
    global_score = edge if job.global_on_edges else region
    pose = job.box.pose
    return job.box.run(lambda x: global_score(pose(x)), lambda x: edge(pose(x)))


def hidden_points(problem: Problem, config: CalibrationConfig) -> Array | None:
    """The arms' channel exits (robot frame) when they sit beside the lens, out of view."""
    if not config.search.channels_beside_lens:
        return None
    return np.array([arm.T_robot_arm[:3, 3] for arm in problem.surgery.arms])


def label_free_region_score(problem: Problem, config: CalibrationConfig) -> SampledMapScore:
    """The first round's region contrast at the coarse scale (greyness and motion maps,
    blurred): the label-free evidence of all frames, for the anchor search to weigh."""
    camera = problem.camera.scaled(config.maps.coarse_scale)
    view = resized_view(problem.view, camera)
    images = [resize_image(im, camera) for im in problem.images]
    w = config.maps.motion_weight
    maps = [((g + w * m) / (1.0 + w)).astype(np.float32)
            for g, m in zip([greyness_map(im, view) for im in images], motion_maps(images), strict=True)]
    blur = config.maps.coarse_blur_px * config.maps.coarse_scale
    blurred = [cv2.GaussianBlur(m, (0, 0), blur) for m in maps] if blur > 0 else maps
    return SampledMapScore(blurred, camera, problem.tubes, _RING_FULL_RES_PX * config.maps.coarse_scale,
                           hidden_points_robot=hidden_points(problem, config), view=view)


class _FineStage:
    """Refinement at the fine resolution, and the colour model a pose implies."""

    def __init__(self, problem: Problem, config: CalibrationConfig):
        self.problem = problem
        self.camera = problem.camera.scaled(config.maps.fine_scale)
        self.view = resized_view(problem.view, self.camera)
        self.images = [resize_image(im, self.camera) for im in problem.images]
        self.bins = [colour_bins(im) for im in self.images]
        self.ring_px = max(1, round(_RING_FULL_RES_PX * config.maps.fine_scale))
        k = 2 * self.ring_px + 1
        self.kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        self.config = config

    def colour_model_at(self, x: Array) -> NDArray[np.float32]:
        """The colour log-likelihood ratios that pose x implies: its projections' pixels
        (eroded) against a ring around them, pooled over all frames."""
        T = self.problem.transform(x)
        fg, bg = [], []
        for i in range(len(self.bins)):
            s = self.problem.render(i, T, self.camera)
            inner = cv2.erode(s, np.ones((3, 3), np.uint8))
            ring = cv2.dilate(s, self.kernel) - s
            fg.append(_in_view(inner.astype(bool), self.view))
            bg.append(_in_view(ring.astype(bool), self.view))
        return colour_model(self.bins, fg, bg)

    def score(self, maps: list[NDArray[np.float32]]) -> SampledMapScore:
        edge = self.config.maps.edge_px * self.config.maps.fine_scale
        return SampledMapScore(maps, self.camera, self.problem.tubes, self.ring_px, edge_px=edge,
                               hidden_points_robot=hidden_points(self.problem, self.config), view=self.view)

    def refine(self, x0: Array, score: SampledMapScore, trace: list[TraceEntry], label: str) -> Array:
        """Nelder-Mead on the edge contrast of the round's fine maps."""
        p = self.problem

        def cost(v: Array) -> float:
            s = score(p.transform(v))
            trace.append(TraceEntry(label, 0, tuple(v), s, s))
            return s

        step = 0.04 * (p.upper - p.lower)
        return nelder_mead_refine(
            cost, x0, step, p.lower, p.upper, max_evaluations=self.config.refine_evaluations
        ).x


def _in_view(mask: NDArray[np.bool_], view: NDArray[np.bool_] | None) -> NDArray[np.bool_]:
    return mask if view is None else mask & view


def _coarse_round(
    problem: Problem, config: CalibrationConfig, maps: list[NDArray[np.float32]], round_: int,
    trace: list[TraceEntry],
) -> tuple[list[Array], int]:
    """One global round on the given coarse maps: candidates (best first) and evaluations."""
    iterations = config.search.coarse_iterations if config.iterations is None else config.iterations
    camera = problem.camera.scaled(config.maps.coarse_scale)
    view = resized_view(problem.view, camera)
    jobs = [
        _CoarseJob(
            maps=maps,
            camera=camera,
            tubes=problem.tubes,
            ring_px=_RING_FULL_RES_PX * config.maps.coarse_scale,
            edge_px=config.maps.edge_px * config.maps.coarse_scale,
            global_on_edges=r % 2 == 1,
            blur_px=config.maps.coarse_blur_px * config.maps.coarse_scale,
            hidden=hidden_points(problem, config),
            view=view,
            box=BoxSearch(
                T_guess=problem.T_guess, pivot=problem.pivot, lower=problem.lower, upper=problem.upper,
                iterations=iterations, seed=(config.seed * 100 + round_) * 100 + r,
                local_starts=config.search.local_starts, local_evaluations=config.search.local_evaluations,
                start=problem.centre,  # the box's centre, evaluated first
            ),
        )
        for r in range(max(1, config.search.restarts))
    ]
    coarse = run_jobs(_run_coarse, jobs, config.workers)
    for r, c in enumerate(coarse):
        c.record(trace, f"round{round_}", r)
    local_x = np.array([x for c in coarse for x in c.local_x])
    local_s = np.array([s for c in coarse for s in c.local_score])
    local = len(jobs) * config.search.local_starts * config.search.local_evaluations
    evaluations = sum(len(c.score) for c in coarse) + local
    return distinct_best(local_x, local_s, config.search.candidates, problem.lower, problem.upper), evaluations


class Judge:
    """The robust search's final word on a pose: F'1 of the GrabCut seeded by its projection,
    plus the region contrast on the motion maps, plus the agreement with labellers' masks
    when given; a pose that shows a hidden point is rejected. `close()` ends its workers."""

    def __init__(
        self, problem: Problem, config: CalibrationConfig, agreement: Callable[[Array], float] | None = None,
        fine: _FineStage | None = None, fine_motion: list[NDArray[np.float32]] | None = None,
    ) -> None:
        fine = fine if fine is not None else _FineStage(problem, config)
        fine_motion = fine_motion if fine_motion is not None else motion_maps(fine.images)
        self.problem, self.config, self.agreement = problem, config, agreement
        # The paper's F'1 is a poor guide over the whole box but separates near-ties among
        # candidates that all lie on or beside the tool: it makes the final choice.
        self.f1 = PaperCost(problem, config.judge.cost, config.workers)
        # F'1 alone can prefer a static grey structure that the projection happens to follow;
        # what the arms do that no structure does is move, so the judge adds the region
        # contrast on the motion maps (near zero for every candidate when nothing moves).
        self.motion = SampledMapScore(
            [cv2.GaussianBlur(m, (0, 0), config.maps.coarse_blur_px * config.maps.fine_scale) for m in fine_motion],
            fine.camera, problem.tubes, fine.ring_px, view=fine.view,
        )
        self.hidden = hidden_points(problem, config)

    def __call__(self, x: Array) -> tuple[float, float]:
        """The judged value of the pose `x` and its F'1."""
        T = self.problem.transform(x)
        f1 = self.f1(x)
        value = f1 + self.config.maps.motion_weight * self.motion(T)
        if self.agreement is not None:
            # The labeller's masks outweigh any label-free near-tie.
            value += self.config.corrections.judge_weight * self.agreement(T)
        if self.hidden is not None and shows_any(T, self.hidden, self.problem.camera):
            value -= 10.0  # rejected, but still ordered should every candidate be
        return value, f1

    def close(self) -> None:
        self.f1.close()


def calibrate_robust(
    problem: Problem, config: CalibrationConfig, progress: ProgressCallback | None,
    agreement: Callable[[Array], float] | None = None, anchor: Array | None = None,
) -> tuple[Array, float, float, list[TraceEntry], int]:
    """T* (x), its judged value and F'1, the trace and the number of evaluations.
    `agreement` (of a pose with labellers' corrected masks, 0 to 1) joins the judge's value
    at `config.corrections.judge_weight`; `anchor`, the pose that agrees best with them, is
    refined and judged in the first round beside the search's own candidates."""
    coarse_cam = problem.camera.scaled(config.maps.coarse_scale)
    coarse_view = resized_view(problem.view, coarse_cam)
    coarse_images = [resize_image(im, coarse_cam) for im in problem.images]
    coarse_bins = [colour_bins(im) for im in coarse_images]
    fine = _FineStage(problem, config)
    # Every map is averaged with the motion map: tool-like and moving.
    coarse_motion = motion_maps(coarse_images)
    fine_motion = motion_maps(fine.images)

    def with_motion(maps: list[NDArray[np.float32]], moving: list[NDArray[np.float32]]) -> list[NDArray[np.float32]]:
        w = config.maps.motion_weight
        return [((m + w * c) / (1.0 + w)).astype(np.float32) for m, c in zip(maps, moving, strict=True)]

    coarse_maps = with_motion([greyness_map(im, coarse_view) for im in coarse_images], coarse_motion)
    fine_maps = with_motion([greyness_map(im, fine.view) for im in fine.images], fine_motion)
    judge = Judge(problem, config, agreement, fine, fine_motion)

    trace: list[TraceEntry] = []
    evaluations = 0
    best_x, best_value, best_f1 = problem.centre.copy(), -np.inf, 0.0
    # The previous round's best judged poses; in the first, the anchor: the label-free search
    # can end on something else that looks like a tool (an undescribed instrument), and the
    # judge can only prefer the pose the corrections point to if it is among its candidates.
    carried: list[Array] = [] if anchor is None else [anchor]
    rounds = max(1, config.search.rounds)
    try:
        for round_ in range(rounds):
            if progress is not None:
                progress(CalibrationProgress("coarse search", round_, rounds, max(best_value, 0.0)))
            candidates, n = _coarse_round(problem, config, coarse_maps, round_, trace)
            evaluations += n
            score = fine.score(fine_maps)
            refined = []
            for k, cand in enumerate(candidates + carried):
                x = fine.refine(cand, score, trace, f"round{round_}-fine-{k}") if config.refine else cand
                refined.append((score(problem.transform(x)), k, x))
                if progress is not None:
                    progress(CalibrationProgress("fine search", k + 1, len(candidates), max(best_value, 0.0)))
            # GrabCut is costly: it judges only the best few by the maps' own score, and the
            # previous round's best poses refined on this round's sharper maps: a pose that
            # only partly covers the tool gets there once the colour model is known.
            new_poses = sorted(refined[: len(candidates)], key=lambda r: -r[0])[: config.judge.judged]
            judged = []
            for _, k, x in new_poses + refined[len(candidates):]:
                value, f1 = judge(x)
                judged.append((value, x))
                trace.append(TraceEntry(f"round{round_}-judge", k, tuple(x), value, max(value, best_value)))
                if value > best_value:
                    best_x, best_value, best_f1 = x, value, f1
            carried = [x for _, x in sorted(judged, key=lambda j: -j[0])[: config.search.carried]]
            # The next round searches the likelihood of the colour model of the best pose so
            # far: once a pose overlaps the tool, its colours make a cleaner map than greyness.
            llr = fine.colour_model_at(best_x)
            coarse_maps = with_motion([likelihood_from_model(b, llr) for b in coarse_bins], coarse_motion)
            fine_maps = with_motion([likelihood_from_model(b, llr) for b in fine.bins], fine_motion)
    finally:
        judge.close()
    evaluations += sum(1 for t in trace if "-fine-" in t.stage) + judge.f1.evaluations
    return best_x, float(best_value), float(best_f1), trace, evaluations

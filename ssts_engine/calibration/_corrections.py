"""Labellers' corrections in the calibration: the anchor search and the agreement of a pose.

A corrected frame fixes where each arm is. The label-free scores only see the image within
the search box around the user's guess; the agreement of a pose's projection with the
corrected masks sees it from anywhere, so it first anchors the search (a global search over a
wider box on a cheap, smooth agreement score), and the judge then adds it to its value so
that no label-free near-tie draws T* off the labeller's masks.

The anchor's score, per corrected frame and arm (arms apart, so that a pose that draws one
arm where the other is gains nothing), on the working grid reduced to `anchor_scale`:
the IoU of the arm's silhouette with its corrected mask, minus a chamfer term that still
has a slope where the two do not overlap: the distance from the projected centreline's
samples in view to the mask, and from the mask's pixels to the projected tube (whether it
lies in the image or not), over the image diagonal. Pixels beyond the field of view take
no part: the labeller saw nothing there.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from .._parallel import run_jobs
from ..camera import keep_in_view, mask_to_raw, mask_to_undistorted, resized_view, visible_pixels
from ..corrections import CorrectedFrame
from ..errors import SstsError
from ..render.raster import Tube, rasterize_tubes
from ..search import nelder_mead_refine
from ..surgery import Camera
from ._box_search import BoxResult, BoxSearch
from ._maps import SampledMapScore, _resample, shows_any
from ._problem import Array, Problem
from ._robust import label_free_region_score
from ._types import CalibrationConfig, CalibrationProgress, ProgressCallback, TraceEntry

BoolMask = NDArray[np.bool_]

_SPACING_MM = 1.5  # centreline samples of the chamfer term
_MASK_SAMPLES = 400  # mask pixels per arm the reverse chamfer measures from
_REJECTED = -10.0  # a pose that shows a channel exit


@dataclass(frozen=True)
class CorrectedView:
    """One corrected frame as the calibration uses it: its index, its arms' tubes (robot
    frame), each arm's corrected mask on the working (undistorted) grid kept to the view,
    and on the raw grid kept to the camera's visible pixels."""

    index: int
    tubes: tuple[Tube, ...]
    working: tuple[BoolMask, ...]
    raw: tuple[BoolMask, ...]


def corrected_views(problem: Problem, corrections: Sequence[CorrectedFrame],
                    bending_samples: int = 16) -> list[CorrectedView]:
    """The corrections checked against the surgery and moved onto the working grid.

    Raises:
        SstsError: an image not of the camera's size, joints not one per arm, an index twice.
    """
    cam = problem.surgery.camera
    arms = len(problem.surgery.arms)
    seen: set[int] = set()
    views = []
    for c in corrections:
        if c.image.shape != (cam.height, cam.width, 3) or c.image.dtype != np.uint8:
            raise SstsError(
                f"corrected frame {c.index}: expected an RGB uint8 image of {cam.height}x{cam.width}x3 "
                f"(the camera's size), got {c.image.dtype} {c.image.shape}"
            )
        if len(c.joints) != arms:
            raise SstsError(
                f"corrected frame {c.index}: expected joint values for {arms} arm(s), got {len(c.joints)}"
            )
        if c.index in seen:
            raise SstsError(f"corrected frame {c.index} is given twice")
        seen.add(c.index)
        # Nearest neighbour: a label map's values are arms, not intensities.
        working = mask_to_undistorted(c.labels, problem.lens)
        visible = visible_pixels(cam)
        views.append(CorrectedView(
            index=c.index,
            tubes=tuple(problem._tubes(c.joints, bending_samples)),
            working=tuple(_in_view(working == a + 1, problem.view) for a in range(arms)),
            raw=tuple(_in_view(c.labels == a + 1, visible) for a in range(arms)),
        ))
    return views


def _in_view(mask: BoolMask, view: BoolMask | None) -> BoolMask:
    return np.asarray(mask if view is None else mask & view)


def _iou(a: BoolMask, b: BoolMask) -> float:
    union = np.count_nonzero(a | b)
    # An arm the labeller saw nowhere that the pose draws nowhere in view agrees.
    return np.count_nonzero(a & b) / union if union else 1.0


@dataclass(frozen=True)
class Agreement:
    """How a pose's projection agrees with the corrected masks: per corrected frame (index),
    each arm's IoU on the raw grid, within the camera's visible pixels."""

    frames: dict[int, tuple[float, ...]]

    @property
    def mean(self) -> float:
        """The mean per-arm IoU over all corrected frames."""
        return float(np.mean([v for arms in self.frames.values() for v in arms]))

    def frame_means(self) -> dict[int, float]:
        return {i: float(np.mean(v)) for i, v in self.frames.items()}


def agreement(problem: Problem, views: Sequence[CorrectedView], T_cam_robot: Array) -> Agreement:
    """Each arm's IoU of its projection at `T_cam_robot` with its corrected mask, on the raw
    grid (the one the labeller drew on), kept to the field of view like the labels."""
    camera = problem.surgery.camera
    frames = {}
    for v in views:
        ious = []
        for tube, mask in zip(v.tubes, v.raw, strict=True):
            drawn = keep_in_view(mask_to_raw(rasterize_tubes([tube], problem.camera, T_cam_robot), problem.lens),
                                 camera)
            ious.append(_iou(drawn != 0, mask))
        frames[v.index] = tuple(ious)
    return Agreement(frames)


class AnchorScore:
    """The anchor search's score of a pose (see the module's docstring), at one scale; in
    [-1 - chamfer_weight, 1], 1 where every arm's silhouette is its corrected mask."""

    def __init__(self, views: Sequence[CorrectedView], camera: Camera, view: BoolMask | None,
                 chamfer_weight: float, hidden_points_robot: Array | None = None):
        self.camera = camera
        self.view = view
        self.chamfer_weight = chamfer_weight
        self.hidden = hidden_points_robot
        self.diagonal = float(np.hypot(camera.width, camera.height))
        self.arms: list[_ArmTarget] = []
        for v in views:
            for tube, mask in zip(v.tubes, v.working, strict=True):
                small = cv2.resize(mask.astype(np.float32), (camera.width, camera.height),
                                   interpolation=cv2.INTER_AREA) >= 0.5
                small = _in_view(small, view)
                self.arms.append(_ArmTarget.of(tube, small))

    def __call__(self, T_cam_robot: Array) -> float:
        if self.hidden is not None and shows_any(T_cam_robot, self.hidden, self.camera):
            return _REJECTED
        return float(np.mean([self._arm(a, T_cam_robot) for a in self.arms]))

    def _arm(self, arm: _ArmTarget, T: Array) -> float:
        cam = self.camera
        drawn = rasterize_tubes([arm.tube], cam, T) != 0
        iou = _iou(_in_view(drawn, self.view), arm.mask)
        p = arm.points @ T[:3, :3].T + T[:3, 3]
        front = p[:, 2] > 1.0 + arm.tube.radius_mm
        if not front.any():
            return iou - self.chamfer_weight
        z = p[front, 2]
        u = cam.fx * p[front, 0] / z + cam.cx
        v = cam.fy * p[front, 1] / z + cam.cy
        rho = 0.5 * (cam.fx + cam.fy) * arm.tube.radius_mm / z
        x, y = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
        inside = (x >= 0) & (x < cam.width) & (y >= 0) & (y < cam.height)
        if self.view is not None:
            inside[inside] = self.view[y[inside], x[inside]]
        if arm.samples.size == 0:
            # Nothing labelled: the arm should be drawn nowhere in view.
            return iou - self.chamfer_weight * float(inside.mean())
        # From the drawn centreline (in view) to the mask, and from the mask to the drawn tube.
        forward = float(np.mean(arm.distance[y[inside], x[inside]])) if inside.any() else self.diagonal
        gap = np.hypot(arm.samples[:, None, 0] - u[None, :], arm.samples[:, None, 1] - v[None, :]) - rho[None, :]
        backward = float(np.mean(np.maximum(gap.min(axis=1), 0.0)))
        chamfer = min(1.0, 0.5 * (forward + backward) / self.diagonal)
        return iou - self.chamfer_weight * chamfer


@dataclass(frozen=True)
class _ArmTarget:
    tube: Tube
    mask: BoolMask
    points: Array  # centreline samples (robot frame)
    distance: NDArray[np.float32]  # distance (px) to the mask
    samples: Array  # (k, 2) pixel positions (u, v) of the mask

    @staticmethod
    def of(tube: Tube, mask: BoolMask) -> _ArmTarget:
        points, _ = _resample(tube, _SPACING_MM)
        distance = cv2.distanceTransform((~mask).astype(np.uint8), cv2.DIST_L2, 5).astype(np.float32)
        ys, xs = np.nonzero(mask)
        step = max(1, len(xs) // _MASK_SAMPLES)
        samples = np.stack([xs[::step], ys[::step]], axis=1).astype(np.float64)
        return _ArmTarget(tube, mask, points, distance, samples)


@dataclass(frozen=True)
class _AnchorJob:
    views: list[CorrectedView]
    camera: Camera
    view: BoolMask | None
    chamfer_weight: float
    hidden: Array | None
    label_free: SampledMapScore | None
    label_free_weight: float
    box: BoxSearch


def _run_anchor(job: _AnchorJob) -> BoxResult:
    """One global search of the anchor box and local searches from its best distinct poses.
    Runs in a worker process."""
    score = AnchorScore(job.views, job.camera, job.view, job.chamfer_weight, job.hidden)
    cost = _anchor_cost(score, job.label_free, job.label_free_weight, job.box.pose)
    return job.box.run(cost, cost)


def _anchor_cost(score: AnchorScore, label_free: SampledMapScore | None, weight: float,
                 pose: Callable[[Array], Array]) -> Callable[[Array], float]:
    """The anchor's cost of x: its agreement, plus the label-free region contrast of all
    frames, which tells apart the poses that one corrected frame cannot (one arm seen from
    one viewpoint leaves its roll about its own axis loose; an arm that tissue pushes aside
    is drawn where the model cannot follow)."""

    def cost(x: Array) -> float:
        T = pose(x)
        value = score(T)
        return value if label_free is None else value + weight * label_free(T)

    return cost


def find_anchor(problem: Problem, views: Sequence[CorrectedView], config: CalibrationConfig,
                hidden: Array | None, trace: list[TraceEntry],
                progress: ProgressCallback | None) -> tuple[Array, int]:
    """The pose (x about the guess) that agrees best with the corrected masks, over the
    anchor box, and the number of poses it took."""
    c = config.corrections
    r, t = np.radians(c.anchor_rotation_deg), c.anchor_translation_mm
    upper = np.array([r, r, r, t, t, t])
    lower = -upper
    camera = problem.camera.scaled(c.anchor_scale)
    view = resized_view(problem.view, camera)
    label_free = label_free_region_score(problem, config) if c.label_free_weight > 0 else None
    if progress is not None:
        progress(CalibrationProgress("anchor search", 0, 1, 0.0))
    jobs = [
        _AnchorJob(list(views), camera, view, c.chamfer_weight, hidden, label_free, c.label_free_weight,
                   BoxSearch(problem.T_guess, problem.pivot, lower, upper, c.anchor_iterations,
                             (config.seed * 100 + 99) * 100 + k, c.anchor_local_starts, c.anchor_local_evaluations,
                             start=np.zeros(6)))
        for k in range(max(1, c.anchor_restarts))
    ]
    found = run_jobs(_run_anchor, jobs, config.workers)
    evaluations = 0
    for k, a in enumerate(found):
        a.record(trace, "anchor", k)
        evaluations += len(a.score) + c.anchor_local_starts * c.anchor_local_evaluations
    # The best local poses, polished at twice the scale, where one pixel is half the error.
    candidates = sorted(((s, x) for a in found for x, s in zip(a.local_x, a.local_score, strict=True)),
                        key=lambda e: -e[0])[:2]
    fine_camera = problem.camera.scaled(min(1.0, 2.0 * c.anchor_scale))
    fine = AnchorScore(views, fine_camera, resized_view(problem.view, fine_camera), c.chamfer_weight, hidden)
    polish = _anchor_cost(fine, label_free, c.label_free_weight, problem.transform)
    step = 0.01 * (upper - lower)
    best_x, best_value = np.zeros(6), -np.inf
    for j, (_, x0) in enumerate(candidates):
        refined = nelder_mead_refine(polish, x0, step, lower, upper, max_evaluations=c.anchor_local_evaluations)
        evaluations += refined.evaluations
        trace.append(TraceEntry("anchor-fine", j, tuple(refined.x), refined.value, max(best_value, refined.value)))
        if refined.value > best_value:
            best_x, best_value = refined.x, refined.value
    if progress is not None:
        progress(CalibrationProgress("anchor search", 1, 1, max(best_value, 0.0)))
    return best_x, evaluations

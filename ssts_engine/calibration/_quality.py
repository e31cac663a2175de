"""How far a calibration can be trusted, from label-free evidence only.

A calibration's own score does not tell a pose on the tool from one beside it: a pose beside
the tool, or one that draws the arms too far away and so thinner than they are, inside the
tool along its highlights, can score as well as the true pose or better. What tells them
apart is evidence the search does not optimise, measured along each arm's projected outline
(every millimetre of centreline, both sides of the tube):

- the verdict rests on whether the colour (chromaticity) changes across the outline on both
  sides, instrument inside and tissue outside: a pose beside the tool has tissue on both
  sides of at least one outline, one inside it has metal on both;
- and on whether another pose that draws something else scored nearly as well (a rival), and
  whether enough of the drawn arms lies where the image shows anything to judge at all;
- the rest is reported for the person reading the contact sheet: edges along both outlines
  (the highlights of a pose inside the tool have them too), the share of the drawn arms on
  pixels that show nothing (an image circle's black border, where the true labels of arms
  entering from beyond it lie too), the judge's F'1 per frame, T* at the search box's wall.

The thresholds of `judge` come from generated surgeries with known truth
(bench/calibration_verdict.py); docs/calibration.md and docs/benchmarks.md give them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from ..camera import mask_to_raw, visible_pixels
from ..field_of_view import dark_pixels
from ..render.raster import Tube
from ..surgery import Camera
from ._corrections import Agreement
from ._maps import _resample
from ._paper import PaperCost
from ._problem import Array, Image, Problem
from ._types import CalibrationConfig, TraceEntry

Verdict = Literal["ok", "doubtful", "failed"]
Mask = NDArray[np.uint8]
FloatImage = NDArray[np.float32]

_SPACING_MM = 1.0  # outline probes every millimetre of centreline
_EDGE_SEARCH_PX = np.arange(-4.0, 4.5, 1.0)  # the kinematic model is inexact: an edge within 4 px counts
_EDGE_OVER_TEXTURE = 2.0  # an edge: across-gradient at least twice the frame's median gradient
_INSIDE_PX = np.linspace(4.0, 10.0, 4)  # colour samples inside the outline ...
_OUTSIDE_PX = np.linspace(4.0, 12.0, 4)  # ... and outside it
# A change of colour across the outline: a step of chromaticity (r, g = R, G over R + G + B),
# which neither vignetting nor exposure changes: grey or black instruments against tissue.
_CHROMATICITY_STEP = 2.0  # hundredths
_UNSEEN_BLUR_PX = 2.0
_BORDER_PX = 9  # probes this close to pixels that show nothing see the border's edge, not the tool's
_DISTINCT_IOU = 0.5  # two poses whose silhouettes overlap less than this draw different things
_DISTINCT_SCALE = 0.25
_NO_RIVAL = 1.0  # the ambiguity gap when no judged pose draws something else

# The verdict's thresholds, set on generated surgeries with known truth (docs/calibration.md).
FAILED_COLOUR = 0.30  # colour_both_sides below this: failed
OK_COLOUR = 0.45  # below this: doubtful
RIVAL_GAP = 0.02  # a pose that draws something else within this of T*'s judged score: doubtful
MIN_OUTLINE_POINTS = 30  # fewer outline points in view than this: too little to judge
MAX_UNSEEN_SHARE = 0.9
# With labellers' corrections: the mean per-arm IoU of T*'s projection with their masks. At
# the true pose of the generated surgeries it is 0.67-0.93 per arm on frames where the arms
# move freely (the kinematic model is inexact), as low as 0.2 where tissue pushes an arm
# aside; with the masks moved away from the arms, below 0.2.
OK_AGREEMENT = 0.6
FAILED_AGREEMENT = 0.4
# A pose that agrees this much better than T* (the anchor's): T* was drawn off the masks.
AGREEMENT_DROP = 0.15


@dataclass(frozen=True)
class CalibrationQuality:
    """The verdict on a calibration, the reasons for it and the numbers it rests on.

    `checks` are whole-calibration figures, `frames` per-frame ones (keyed by frame index);
    docs/calibration.md says what each means and where its threshold comes from."""

    verdict: Verdict
    reasons: tuple[str, ...]
    checks: dict[str, float]
    frames: dict[int, dict[str, float]] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "reasons": list(self.reasons),
            "checks": dict(self.checks),
            "frames": {str(i): dict(v) for i, v in self.frames.items()},
        }


@dataclass(frozen=True)
class _Outline:
    """One tube's projected centreline probes: pixel position, unit normal in the image,
    projected radius (px), and whether the point lies in front of the lens."""

    u: Array
    v: Array
    nx: Array
    ny: Array
    rho: Array
    front: NDArray[np.bool_]

    @staticmethod
    def of(tube: Tube, camera: Camera, T_cam_robot: Array) -> _Outline:
        points, tangents = _resample(tube, _SPACING_MM)
        p = points @ T_cam_robot[:3, :3].T + T_cam_robot[:3, 3]
        d = tangents @ T_cam_robot[:3, :3].T
        front = p[:, 2] > 1.0 + tube.radius_mm
        z = np.where(front, p[:, 2], 1e6)
        # The image-plane direction of the centreline: the projection's derivative along d.
        du = camera.fx * (d[:, 0] * z - p[:, 0] * d[:, 2])
        dv = camera.fy * (d[:, 1] * z - p[:, 1] * d[:, 2])
        norm = np.hypot(du, dv) + 1e-12
        return _Outline(
            u=camera.fx * p[:, 0] / z + camera.cx, v=camera.fy * p[:, 1] / z + camera.cy,
            nx=-dv / norm, ny=du / norm, rho=0.5 * (camera.fx + camera.fy) * tube.radius_mm / z, front=front,
        )

    def pixels(self, offsets: NDArray[np.float64], usable: NDArray[np.bool_]) -> tuple[Any, Any, NDArray[np.bool_]]:
        """Pixel indices (n, k) at signed distances `offsets` (n, k) along the normal, and
        which points have all k of them in the image on usable pixels."""
        h, w = usable.shape
        x = np.rint(self.u[:, None] + offsets * self.nx[:, None]).astype(np.int64)
        y = np.rint(self.v[:, None] + offsets * self.ny[:, None]).astype(np.int64)
        inside = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        x, y = np.clip(x, 0, w - 1), np.clip(y, 0, h - 1)
        return y, x, inside.all(axis=1) & usable[y, x].all(axis=1)


def _luminance(image_rgb: Image) -> FloatImage:
    grey: FloatImage = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    return grey


def unseen_pixels(images_rgb: Sequence[Image]) -> NDArray[np.bool_]:
    """Pixels that show nothing in any of the frames (see `field_of_view.dark_pixels`)."""
    return dark_pixels(images_rgb, _UNSEEN_BLUR_PX)


def _usable(unseen: NDArray[np.bool_]) -> NDArray[np.bool_]:
    grown = cv2.dilate(unseen.astype(np.uint8), np.ones((_BORDER_PX, _BORDER_PX), np.uint8))
    usable: NDArray[np.bool_] = grown == 0
    return usable


@dataclass(frozen=True)
class _FrameImage:
    """What the outline probes read of one (undistorted) frame: its gradients, the median
    gradient magnitude (its texture), its chromaticity, and the pixels that show something."""

    gx: FloatImage
    gy: FloatImage
    texture: float
    r: FloatImage  # chromaticity, in hundredths: R / (R + G + B) ...
    g: FloatImage  # ... and G / (R + G + B)
    usable: NDArray[np.bool_]

    @staticmethod
    def of(image_rgb: Image, usable: NDArray[np.bool_]) -> _FrameImage:
        grey = cv2.GaussianBlur(_luminance(image_rgb), (0, 0), 1.0)
        gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
        texture = max(float(np.median(np.hypot(gx, gy)[usable])) if usable.any() else 0.0, 1.0)
        rgb = cv2.GaussianBlur(image_rgb, (0, 0), 1.5).astype(np.float32)
        total = rgb.sum(axis=2) + 1.0
        return _FrameImage(gx, gy, texture, 100.0 * rgb[..., 0] / total, 100.0 * rgb[..., 1] / total, usable)


@dataclass(frozen=True)
class _Sides:
    """Per arm, in one frame: outline points with both sides in view, and of those the ones
    with an image edge, and with a change of colour, on both sides of the tube."""

    points: NDArray[np.int64]
    edges: NDArray[np.int64]
    colour: NDArray[np.int64]


def _frame_images(problem: Problem) -> list[_FrameImage]:
    """What the outline probes read of each (undistorted) calibration frame."""
    usable = _usable(unseen_pixels(problem.images))  # the probes run on the undistorted grid
    if problem.view is not None:
        usable &= problem.view
    return [_FrameImage.of(image, usable) for image in problem.images]


def outline_sides(frame: _FrameImage, tubes: Sequence[Tube], camera: Camera, T_cam_robot: Array) -> _Sides:
    points, edges, colour = [], [], []
    r, g = frame.r, frame.g
    for tube in tubes:
        o = _Outline.of(tube, camera, T_cam_robot)
        seen = o.front & (o.rho > 1.0)
        edge_sides, colour_sides = [], []
        for side in (1.0, -1.0):
            y, x, ok = o.pixels(side * (o.rho[:, None] + _EDGE_SEARCH_PX[None, :]), frame.usable)
            across = np.abs(frame.gx[y, x] * o.nx[:, None] + frame.gy[y, x] * o.ny[:, None]).max(axis=1)
            edge_sides.append(across >= _EDGE_OVER_TEXTURE * frame.texture)
            yi, xi, ok_in = o.pixels(side * np.maximum(o.rho[:, None] - _INSIDE_PX[None, :], 0.0), frame.usable)
            yo, xo, ok_out = o.pixels(side * (o.rho[:, None] + _OUTSIDE_PX[None, :]), frame.usable)
            dr = r[yi, xi].mean(axis=1) - r[yo, xo].mean(axis=1)
            dg = g[yi, xi].mean(axis=1) - g[yo, xo].mean(axis=1)
            colour_sides.append(np.hypot(dr, dg) >= _CHROMATICITY_STEP)
            seen &= ok & ok_in & ok_out
        points.append(np.count_nonzero(seen))
        edges.append(np.count_nonzero(seen & edge_sides[0] & edge_sides[1]))
        colour.append(np.count_nonzero(seen & colour_sides[0] & colour_sides[1]))
    return _Sides(np.array(points), np.array(edges), np.array(colour))


def _mean_iou(a: Sequence[NDArray[np.bool_]], b: Sequence[NDArray[np.bool_]]) -> float:
    values = []
    for m, n in zip(a, b, strict=True):
        union = np.count_nonzero(m | n)
        values.append(np.count_nonzero(m & n) / union if union else 1.0)
    return float(np.mean(values))


def _judged(trace: Sequence[TraceEntry]) -> list[TraceEntry]:
    """The robust search's judged poses, those that show a hidden point (scored -10) left out."""
    return [t for t in trace if t.stage.endswith("-judge") and np.isfinite(t.score) and t.score > -5.0]


def ambiguity(problem: Problem, T_cam_robot: Array, trace: Sequence[TraceEntry]) -> tuple[float, float] | None:
    """The judged score of T* minus that of the best judged pose that draws something else
    (mean silhouette IoU with T*'s below one half), and that IoU; None without judged poses.

    The robust search's judge scores (F'1 plus the motion contrast) compare across rounds;
    the paper's trace holds one cost throughout."""
    judged = _judged(trace)
    if not judged:  # the paper's search: every entry is scored by the one cost
        judged = sorted((t for t in trace if np.isfinite(t.score) and t.score > -1.0), key=lambda t: -t.score)[:20]
    if not judged:
        return None
    camera = problem.camera.scaled(_DISTINCT_SCALE)

    def silhouettes(T: Array) -> list[NDArray[np.bool_]]:
        return [problem.render(i, T, camera) != 0 for i in range(len(problem.frames))]

    best = max(t.score for t in judged)
    star = silhouettes(T_cam_robot)
    for t in sorted(judged, key=lambda t: -t.score):
        overlap = _mean_iou(star, silhouettes(problem.transform(np.array(t.x))))
        if overlap < _DISTINCT_IOU:
            return float(best - t.score), overlap
    return _NO_RIVAL, 1.0


def evidence(
    problem: Problem, labels: dict[int, Mask], x: Array, trace: Sequence[TraceEntry], frame_f1: Sequence[float]
) -> tuple[dict[str, float], dict[int, dict[str, float]], dict[str, float]]:
    """The label-free figures of the pose `x` (`labels`: its masks on the raw grid, `frame_f1`
    its per-frame F'1): whole-calibration checks, per-frame figures, and each arm's share of
    outline with a change of colour on both sides (arms with under MIN_OUTLINE_POINTS outline
    points in view left out)."""
    T = problem.transform(x)
    visible = visible_pixels(problem.surgery.camera)
    unseen_raw = unseen_pixels([f.image for f in problem.frames])
    if visible is not None:
        unseen_raw |= ~visible
    frames: dict[int, dict[str, float]] = {}
    sides: list[_Sides] = []
    area = unseen = 0
    for k, (f, image) in enumerate(zip(problem.frames, _frame_images(problem), strict=True)):
        s = outline_sides(image, problem.tubes[k], problem.camera, T)
        sides.append(s)
        # The drawn arms before they are kept to the field of view: how much lies beyond it.
        m = mask_to_raw(problem.render(k, T), problem.lens) != 0
        n, hidden = int(np.count_nonzero(m)), int(np.count_nonzero(m & unseen_raw))
        area, unseen = area + n, unseen + hidden
        seen = max(1, int(s.points.sum()))
        frames[f.index] = {
            "colour_both_sides": float(s.colour.sum()) / seen, "edges_both_sides": float(s.edges.sum()) / seen,
            "f1_prime": float(frame_f1[k]), "unseen_share": hidden / max(1, n),
        }
    points = np.sum([s.points for s in sides], axis=0)
    colour = np.sum([s.colour for s in sides], axis=0)
    edges = np.sum([s.edges for s in sides], axis=0)
    per_arm = colour / np.maximum(points, 1)
    judged_arms = points >= MIN_OUTLINE_POINTS  # a few outline points of an arm are no share to judge by
    arms = {arm.name: float(c) for arm, c, ok in zip(problem.surgery.arms, per_arm, judged_arms, strict=True) if ok}
    f1 = np.asarray(frame_f1, dtype=np.float64)
    checks = {
        "colour_both_sides": float(colour.sum()) / max(1, int(points.sum())),
        "colour_worst_arm": float(per_arm[judged_arms].min()) if judged_arms.any() else 0.0,
        "edges_both_sides": float(edges.sum()) / max(1, int(points.sum())),
        "outline_points": float(points.sum()),
        "unseen_share": unseen / max(1, area),
        "f1_mean": float(f1.mean()),
        "f1_worst_frame": float(f1.min()),
        "at_bounds": float(np.max(np.abs(x - problem.centre)
                                  / np.where(problem.half_width > 0, problem.half_width, 1.0))),
    }
    rival = ambiguity(problem, T, trace)
    if rival is not None:
        checks["rival_gap"], checks["rival_iou"] = rival
    return checks, frames, arms


def judge(checks: dict[str, float], arms: dict[str, float]) -> tuple[Verdict, tuple[str, ...]]:
    """The verdict and its reasons from the checks and the arms' colour figures (thresholds:
    docs/calibration.md)."""
    failed: list[str] = []
    doubtful: list[str] = []
    colour = checks["colour_both_sides"]
    by_arm = f" (by arm: {', '.join(f'{name} {c:.0%}' for name, c in arms.items())})" if len(arms) > 1 else ""
    if checks["outline_points"] < MIN_OUTLINE_POINTS or checks["unseen_share"] > MAX_UNSEEN_SHARE:
        doubtful.append(
            f"too little of the drawn arms lies where the image shows anything ({checks['unseen_share']:.0%} of "
            "them on pixels that show nothing) to judge T*"
        )
    elif colour < FAILED_COLOUR:
        failed.append(
            f"along only {colour:.0%} of the drawn outlines does the colour change from instrument to tissue on "
            f"both sides{by_arm}: the arms are drawn beside the instruments, or inside them too thin"
        )
    elif colour < OK_COLOUR:
        doubtful.append(
            f"along only {colour:.0%} of the drawn outlines does the colour change from instrument to tissue on "
            f"both sides{by_arm}: part of the drawn arms may lie beside the instruments"
        )
    if checks.get("rival_gap", _NO_RIVAL) < RIVAL_GAP:
        doubtful.append(
            f"another pose that draws the arms elsewhere scored nearly as well ({checks['rival_gap']:.3f} less)"
        )
    if failed:
        return "failed", tuple(failed + doubtful)
    if doubtful:
        return "doubtful", tuple(doubtful)
    return "ok", ()


def second_opinion(
    problem: Problem, x: Array, own: float, trace: Sequence[TraceEntry], margin: float, step: float
) -> tuple[Array, float, float] | None:
    """Among the judged poses within `margin` of the best judged score, the one whose outlines
    change colour on both sides most (the evidence the verdict rests on), when that share is at
    least `step` above `own`, T*'s (`x`), and at least the verdict's `ok` level: the pose, its
    judged score and its share; None otherwise.

    The judge's F'1 can prefer by a hundredth or two a pose that draws an arm beside its
    instrument over one on it (docs/calibration.md, "A second opinion")."""
    judged = _judged(trace)
    if not judged:
        return None
    best = max(t.score for t in judged)
    images = _frame_images(problem)

    def colour_share(pose: Array) -> tuple[float, float]:
        T = problem.transform(pose)
        sides = [outline_sides(image, problem.tubes[k], problem.camera, T) for k, image in enumerate(images)]
        points = float(np.sum([s.points.sum() for s in sides]))
        return float(np.sum([s.colour.sum() for s in sides])) / max(1.0, points), points

    chosen: tuple[Array, float, float] | None = None
    for t in sorted(judged, key=lambda t: -t.score):
        pose = np.array(t.x)
        if best - t.score > margin or np.allclose(pose, x):
            continue
        share, points = colour_share(pose)
        if points >= MIN_OUTLINE_POINTS and share >= max(OK_COLOUR, own + step) and (
            chosen is None or share > chosen[2]
        ):
            chosen = (pose, float(t.score), share)
    return chosen


def passed_over(quality: CalibrationQuality, passed_score: float, score: float, passed_share: float,
                share: float) -> CalibrationQuality:
    """The verdict on a T* that the second opinion chose over the best judged pose: never `ok`,
    for T* rests on the very check the verdict reads; the reason says what was passed over."""
    reason = (
        f"the best judged pose (score {passed_score:.3f}) draws the arms where the colour changes across "
        f"{passed_share:.0%} of their outlines; T*, judged nearly as well ({score:.3f}), draws them where it "
        f"changes across {share:.0%}: look at the contact sheet"
    )
    checks = {**quality.checks, "passed_over_score": passed_score, "passed_over_colour": passed_share}
    verdict: Verdict = "failed" if quality.verdict == "failed" else "doubtful"
    return CalibrationQuality(verdict, (reason, *quality.reasons), checks, quality.frames)


def judge_with_corrections(
    verdict: Verdict, reasons: tuple[str, ...], agreed: Agreement, best: Agreement | None = None
) -> tuple[Verdict, tuple[str, ...]]:
    """The verdict once labellers' corrections are known: their masks are stronger evidence
    than any label-free check, so T*'s agreement with them decides, and the label-free
    reasons follow as what they are. `best`: the agreement of the pose that agrees best
    (the anchor search's), where known."""
    by_frame = agreed.frame_means()
    mean = agreed.mean
    listed = ", ".join(f"{i} ({v:.2f})" for i, v in sorted(by_frame.items()))
    label_free = tuple(f"label-free evidence: {r}" for r in reasons)
    if mean < FAILED_AGREEMENT:
        low = sorted(i for i, v in by_frame.items() if v < FAILED_AGREEMENT) or sorted(by_frame)
        return "failed", (
            f"T*'s projection disagrees with the labeller's masks on frame(s) {', '.join(map(str, low))} "
            f"(mean IoU by arm {mean:.2f}; by frame {listed}): the arms are drawn elsewhere than the labeller saw them",
            *label_free,
        )
    low = sorted(i for i, v in by_frame.items() if v < FAILED_AGREEMENT)
    if low:
        return "doubtful", (
            f"T*'s projection disagrees with the labeller's masks on frame(s) {', '.join(map(str, low))} "
            f"(IoU by frame {listed}) while it agrees with the others: check those corrections",
            *label_free,
        )
    if best is not None and best.mean - mean > AGREEMENT_DROP:
        return "doubtful" if verdict != "failed" else "failed", (
            f"T*'s projection agrees less with the labeller's masks (mean IoU by arm {mean:.2f}; by frame {listed}) "
            f"than another pose's ({best.mean:.2f}): the label-free evidence drew T* off them, or the "
            "kinematic model cannot follow the arms on the corrected frames",
            *label_free,
        )
    if mean < OK_AGREEMENT:
        return "doubtful" if verdict != "failed" else "failed", (
            f"T*'s projection agrees only in part with the labeller's masks (mean IoU by arm {mean:.2f}; "
            f"by frame {listed})",
            *label_free,
        )
    return "ok", (
        f"T*'s projection agrees with the labeller's masks (mean IoU by arm {mean:.2f}; by frame {listed}): "
        "the corrections vouch for it",
        *label_free,
    )


def assess_problem(
    problem: Problem, labels: dict[int, Mask], x: Array, trace: Sequence[TraceEntry], config: CalibrationConfig,
    agreed: Agreement | None = None, best: Agreement | None = None,
) -> CalibrationQuality:
    """The verdict on the pose `x` of the problem (`labels`: its masks on the raw grid);
    `agreed`: its agreement with labellers' corrected masks, where there are any; `best`:
    that of the pose that agrees best with them (the anchor), where it is known."""
    cost = PaperCost(problem, config.judge.cost, config.workers)
    try:
        frame_f1 = cost.frame_scores(problem.transform(x))
    finally:
        cost.close()
    checks, frames, arms = evidence(problem, labels, x, trace, frame_f1)
    verdict, reasons = judge(checks, arms)
    if agreed is not None:
        by_frame = agreed.frame_means()
        checks["correction_agreement"] = agreed.mean
        checks["correction_worst_frame"] = min(by_frame.values())
        checks["correction_worst_arm"] = min(v for arms_ in agreed.frames.values() for v in arms_)
        for i, v in by_frame.items():
            if i in frames:
                frames[i]["correction_iou"] = v
        if best is not None:
            checks["correction_agreement_anchor"] = best.mean
        verdict, reasons = judge_with_corrections(verdict, reasons, agreed, best)
    return CalibrationQuality(verdict, reasons, checks, frames)

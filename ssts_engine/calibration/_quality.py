"""How far a calibration can be trusted, from label-free evidence only.

A calibration's own score does not tell a pose on the tool from one beside it (both can
score alike, and a search that ended beside the tool often scores higher). What does is
evidence the score does not optimise directly, measured on generated surgeries with known
truth (bench/calibration_verdict.py, docs/calibration.md):

- whether the projected outlines lie on image edges (the gradient across the outline
  against the same measure on parallel outlines a few pixels inside and outside it);
- how much of the silhouette lies on pixels that show nothing (black borders of an image
  circle, vignetted corners: dark in every calibration frame);
- whether the frames agree (the per-frame F'1, its worst frame);
- whether another pose, far from T* in what it draws, scored nearly as well (ambiguity).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from ..render.raster import Tube
from ..surgery import Camera
from ._maps import _resample
from ._paper import PaperCost
from ._problem import Array, Image, Problem
from ._types import CalibrationConfig, TraceEntry

Verdict = Literal["ok", "doubtful", "failed"]
Mask = NDArray[np.uint8]
FloatImage = NDArray[np.float32]

_EDGE_OFFSETS_PX = (-12.0, -8.0, 8.0, 12.0)  # the parallel outlines the outline is compared with
_EDGE_HALF_WIDTH_PX = 1.5
_DARK_BLUR_PX = 2.0
_DISTINCT_IOU = 0.5  # two poses whose silhouettes overlap less than this draw different things
_DISTINCT_SCALE = 0.25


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

    @staticmethod
    def from_dict(doc: dict[str, Any]) -> CalibrationQuality:
        return CalibrationQuality(
            verdict=doc["verdict"],
            reasons=tuple(doc.get("reasons", ())),
            checks={str(k): float(v) for k, v in doc.get("checks", {}).items()},
            frames={int(i): {str(k): float(v) for k, v in f.items()} for i, f in doc.get("frames", {}).items()},
        )


def luminance(image_rgb: Image) -> FloatImage:
    grey: FloatImage = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2GRAY).astype(np.float32)
    return grey


def unseen_pixels(images_rgb: Sequence[Image]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """Pixels that show nothing in any frame (out of view: an image circle's black border)
    and pixels that are dark in every frame (those and vignetted corners), on the raw grid.

    A pixel the arms cross is bright in some frame or the scene behind it is; a border
    stays black whatever moves, so the brightest value a pixel takes over the frames
    tells them apart."""
    brightest = np.max(np.stack([cv2.GaussianBlur(luminance(im), (0, 0), _DARK_BLUR_PX) for im in images_rgb]), axis=0)
    reference = max(float(np.percentile(brightest, 95)), 1.0)
    out_of_view = brightest < max(12.0, 0.06 * reference)
    dark = brightest < 0.2 * reference
    return out_of_view, dark


def _signed_distance(mask: Mask) -> FloatImage:
    """Distance to the mask's outline: negative inside, positive outside."""
    outside = cv2.distanceTransform((mask == 0).astype(np.uint8), cv2.DIST_L2, 5)
    inside = cv2.distanceTransform((mask != 0).astype(np.uint8), cv2.DIST_L2, 5)
    return (outside - inside).astype(np.float32)


def outline_contrast(
    gx: FloatImage, gy: FloatImage, mask: Mask, usable: NDArray[np.bool_]
) -> tuple[float, float]:
    """Mean image gradient across the mask's outline against the same across parallel
    outlines inside and outside it; and the outline's share in `usable` pixels.

    The gradient is taken along the outline's normal (the signed distance's gradient), so
    texture that runs along the outline counts for little; the ratio is about 1 where the
    outline lies on no edge."""
    if not mask.any() or mask.all():
        return 0.0, 0.0
    d = _signed_distance(mask)
    nx = cv2.Sobel(d, cv2.CV_32F, 1, 0, ksize=3)
    ny = cv2.Sobel(d, cv2.CV_32F, 0, 1, ksize=3)
    norm = np.sqrt(nx * nx + ny * ny) + 1e-6
    across = np.abs(gx * nx + gy * ny) / norm
    on = (np.abs(d) <= _EDGE_HALF_WIDTH_PX)
    on_usable = on & usable
    share = float(np.count_nonzero(on_usable)) / max(1, int(np.count_nonzero(on)))
    if np.count_nonzero(on_usable) < 10:
        return 0.0, share
    rings = [(np.abs(d - o) <= _EDGE_HALF_WIDTH_PX) & usable for o in _EDGE_OFFSETS_PX]
    ring_values = [float(across[r].mean()) for r in rings if np.count_nonzero(r) >= 10]
    if not ring_values:
        return 0.0, share
    return float(across[on_usable].mean()) / max(float(np.mean(ring_values)), 1e-3), share


def image_gradients(image_rgb: Image) -> tuple[FloatImage, FloatImage]:
    grey = cv2.GaussianBlur(luminance(image_rgb), (0, 0), 1.0)
    return cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)


_SIDE_SPACING_MM = 1.0
_SIDE_SEARCH_PX = np.arange(-4.0, 4.5, 1.0)  # the model is inexact: an edge within 4 px counts
_EDGE_OVER_TEXTURE = 2.0  # an edge: across-gradient at least this many times the frame's median gradient


def side_edges(
    image_rgb: Image, tubes: Sequence[Tube], camera: Camera, T_cam_robot: Array, usable: NDArray[np.bool_]
) -> tuple[float, float, int]:
    """Along each projected tube (every millimetre of centreline), whether an image edge runs
    along its left and along its right outline: the share of points with edges on both sides,
    the share with one on at least one side, and the number of points looked at.

    A pose beside the tool can share one outline with it (a tube drawn one width off), which an
    outline-wide average still rewards; both sides at once it cannot."""
    gx, gy = image_gradients(image_rgb)
    magnitude = np.sqrt(gx * gx + gy * gy)
    level = max(float(np.median(magnitude[usable])) if usable.any() else 0.0, 1.0)
    h, w = usable.shape
    both = one = total = 0
    for tube in tubes:
        points, tangents = _resample(tube, _SIDE_SPACING_MM)
        p = points @ T_cam_robot[:3, :3].T + T_cam_robot[:3, 3]
        d = tangents @ T_cam_robot[:3, :3].T
        z = p[:, 2]
        front = z > 1.0 + tube.radius_mm
        z = np.where(front, z, 1e6)
        u = camera.fx * p[:, 0] / z + camera.cx
        v = camera.fy * p[:, 1] / z + camera.cy
        du = camera.fx * (d[:, 0] * z - p[:, 0] * d[:, 2])
        dv = camera.fy * (d[:, 1] * z - p[:, 1] * d[:, 2])
        norm = np.hypot(du, dv) + 1e-12
        nx, ny = -dv / norm, du / norm
        rho = 0.5 * (camera.fx + camera.fy) * tube.radius_mm / z
        strengths = []
        inside = front.copy()
        for side in (1.0, -1.0):
            offsets = side * rho[:, None] + _SIDE_SEARCH_PX[None, :]
            x = np.rint(u[:, None] + offsets * nx[:, None]).astype(np.int64)
            y = np.rint(v[:, None] + offsets * ny[:, None]).astype(np.int64)
            ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
            xc, yc = np.clip(x, 0, w - 1), np.clip(y, 0, h - 1)
            inside &= ok.all(axis=1) & usable[yc, xc].all(axis=1)
            across = np.abs(gx[yc, xc] * nx[:, None] + gy[yc, xc] * ny[:, None])
            strengths.append(across.max(axis=1) / level)
        left, right = strengths
        n = int(np.count_nonzero(inside))
        total += n
        both += int(np.count_nonzero(inside & (np.minimum(left, right) >= _EDGE_OVER_TEXTURE)))
        one += int(np.count_nonzero(inside & (np.maximum(left, right) >= _EDGE_OVER_TEXTURE)))
    if total == 0:
        return 0.0, 0.0, 0
    return both / total, one / total, total


def side_contrast(
    image_rgb: Image, tubes: Sequence[Tube], camera: Camera, T_cam_robot: Array, usable: NDArray[np.bool_],
    inner_px: tuple[float, float] = (3.0, 8.0), outer_px: tuple[float, float] = (3.0, 8.0), threshold: float = 6.0,
) -> tuple[float, int]:
    """The share of centreline points whose two sides both differ in chroma (CIELAB a, b) from
    just inside to just outside the projected outline."""
    lab = cv2.cvtColor(cv2.GaussianBlur(image_rgb, (0, 0), 1.5), cv2.COLOR_RGB2LAB).astype(np.float32)
    a, b = lab[..., 1], lab[..., 2]
    h, w = usable.shape
    both = total = 0
    inner = np.linspace(inner_px[0], inner_px[1], 4)
    outer = np.linspace(outer_px[0], outer_px[1], 4)
    for tube in tubes:
        points, tangents = _resample(tube, _SIDE_SPACING_MM)
        p = points @ T_cam_robot[:3, :3].T + T_cam_robot[:3, 3]
        d = tangents @ T_cam_robot[:3, :3].T
        z = p[:, 2]
        front = z > 1.0 + tube.radius_mm
        z = np.where(front, z, 1e6)
        u = camera.fx * p[:, 0] / z + camera.cx
        v = camera.fy * p[:, 1] / z + camera.cy
        du = camera.fx * (d[:, 0] * z - p[:, 0] * d[:, 2])
        dv = camera.fy * (d[:, 1] * z - p[:, 1] * d[:, 2])
        norm = np.hypot(du, dv) + 1e-12
        nx, ny = -dv / norm, du / norm
        rho = 0.5 * (camera.fx + camera.fy) * tube.radius_mm / z
        ok_all = front.copy()
        diffs = []
        for side in (1.0, -1.0):
            means = []
            for offs in (rho[:, None] - inner[None, :], rho[:, None] + outer[None, :]):
                off = side * np.maximum(offs, 0.0)
                x = np.rint(u[:, None] + off * nx[:, None]).astype(np.int64)
                y = np.rint(v[:, None] + off * ny[:, None]).astype(np.int64)
                ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
                xc, yc = np.clip(x, 0, w - 1), np.clip(y, 0, h - 1)
                ok_all &= ok.all(axis=1) & usable[yc, xc].all(axis=1)
                means.append((a[yc, xc].mean(axis=1), b[yc, xc].mean(axis=1)))
            (ai, bi), (ao, bo) = means
            diffs.append(np.hypot(ai - ao, bi - bo))
        n = int(np.count_nonzero(ok_all))
        total += n
        both += int(np.count_nonzero(ok_all & (np.minimum(diffs[0], diffs[1]) >= threshold)))
    return (both / total if total else 0.0), total


def side_widths(
    image_rgb: Image, tubes: Sequence[Tube], camera: Camera, T_cam_robot: Array, usable: NDArray[np.bool_],
    search: tuple[float, float] = (0.3, 2.5),
) -> NDArray[np.float64]:
    """Per centreline point and side, where along the normal (in units of the projected radius)
    the strongest across-gradient lies, between search[0] and search[1] radii from the centreline."""
    gx, gy = image_gradients(image_rgb)
    h, w = usable.shape
    out = []
    steps = np.linspace(search[0], search[1], 45)
    for tube in tubes:
        points, tangents = _resample(tube, _SIDE_SPACING_MM)
        p = points @ T_cam_robot[:3, :3].T + T_cam_robot[:3, 3]
        d = tangents @ T_cam_robot[:3, :3].T
        z = p[:, 2]
        front = z > 1.0 + tube.radius_mm
        z = np.where(front, z, 1e6)
        u = camera.fx * p[:, 0] / z + camera.cx
        v = camera.fy * p[:, 1] / z + camera.cy
        du = camera.fx * (d[:, 0] * z - p[:, 0] * d[:, 2])
        dv = camera.fy * (d[:, 1] * z - p[:, 1] * d[:, 2])
        norm = np.hypot(du, dv) + 1e-12
        nx, ny = -dv / norm, du / norm
        rho = 0.5 * (camera.fx + camera.fy) * tube.radius_mm / z
        for side in (1.0, -1.0):
            off = side * rho[:, None] * steps[None, :]
            x = np.rint(u[:, None] + off * nx[:, None]).astype(np.int64)
            y = np.rint(v[:, None] + off * ny[:, None]).astype(np.int64)
            ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
            xc, yc = np.clip(x, 0, w - 1), np.clip(y, 0, h - 1)
            ok = ok.all(axis=1) & usable[yc, xc].all(axis=1) & front & (rho > 4.0)
            across = np.abs(gx[yc, xc] * nx[:, None] + gy[yc, xc] * ny[:, None])
            out.append(steps[np.argmax(across, axis=1)][ok])
    return np.concatenate(out) if out else np.zeros(0)


def _mean_iou(a: Sequence[Mask], b: Sequence[Mask]) -> float:
    values = []
    for m, n in zip(a, b, strict=True):
        union = np.count_nonzero(m | n)
        values.append(np.count_nonzero(m & n) / union if union else 1.0)
    return float(np.mean(values))


def ambiguity(problem: Problem, T_cam_robot: Array, trace: Sequence[TraceEntry]) -> tuple[float, float]:
    """The judge's score of T* minus that of the best pose the search judged that draws
    something else (mean silhouette IoU with T*'s below one half), and that pose's IoU;
    (1.0, 1.0) when every judged pose draws what T* draws."""
    judged = [t for t in trace if t.stage.endswith("-judge") and np.isfinite(t.score) and t.score > -5.0]
    if not judged:
        judged = [t for t in trace if np.isfinite(t.score) and t.score > -1.0]
        judged = sorted(judged, key=lambda t: -t.score)[:20]
    if not judged:
        return 1.0, 1.0
    camera = problem.camera.scaled(_DISTINCT_SCALE)

    def silhouettes(T: Array) -> list[Mask]:
        return [problem.render(i, T, camera).astype(bool).view(np.uint8) for i in range(len(problem.frames))]

    best = max(t.score for t in judged)
    star = silhouettes(T_cam_robot)
    for t in sorted(judged, key=lambda t: -t.score):
        overlap = _mean_iou([s.astype(bool) for s in star],
                            [s.astype(bool) for s in silhouettes(problem.transform(np.array(t.x)))])
        if overlap < _DISTINCT_IOU:
            return float(best - t.score), overlap
    return 1.0, 1.0


def evidence(
    problem: Problem, labels: dict[int, Mask], T_cam_robot: Array, x: Array, trace: Sequence[TraceEntry],
    frame_f1: Sequence[float],
) -> tuple[dict[str, float], dict[int, dict[str, float]]]:
    """The label-free figures of a calibration (raw grid)."""
    raw = [f.image for f in problem.frames]
    out_of_view, dark = unseen_pixels(raw)
    usable = ~cv2.dilate(out_of_view.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    working_out, _ = unseen_pixels(problem.images)
    working_usable = ~cv2.dilate(working_out.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    per_frame: dict[int, dict[str, float]] = {}
    area = unseen = darkened = 0
    sides = []
    for k, f in enumerate(problem.frames):
        two, one, looked = side_edges(problem.images[k], problem.tubes[k], problem.camera, T_cam_robot, working_usable)
        sides.append((two, one, looked))
        mask = labels[f.index]
        gx, gy = image_gradients(f.image)
        contrast, share = outline_contrast(gx, gy, mask, usable)
        m = mask.astype(bool)
        n = int(np.count_nonzero(m))
        area += n
        unseen += int(np.count_nonzero(m & out_of_view))
        darkened += int(np.count_nonzero(m & dark))
        per_frame[f.index] = {
            "outline_contrast": contrast,
            "outline_in_view": share,
            "f1_prime": float(frame_f1[k]),
            "area_px": float(n),
            "out_of_view_share": float(np.count_nonzero(m & out_of_view)) / max(1, n),
            "edges_both_sides": two,
            "edges_one_side": one,
        }
    contrasts = np.array([v["outline_contrast"] for v in per_frame.values()])
    f1 = np.asarray(frame_f1, dtype=np.float64)
    gap, other_iou = ambiguity(problem, T_cam_robot, trace)
    width = problem.upper
    looked_at = sum(t[2] for t in sides)
    checks = {
        "edges_both_sides": sum(t[0] * t[2] for t in sides) / max(1, looked_at),
        "edges_one_side": sum(t[1] * t[2] for t in sides) / max(1, looked_at),
        "edges_both_sides_median": float(np.median([t[0] for t in sides if t[2] > 0] or [0.0])),
        "outline_contrast": float(np.median(contrasts)),
        "outline_contrast_low": float(np.percentile(contrasts, 20)),
        "frames_on_edges": float(np.mean(contrasts >= 1.3)),
        "out_of_view_share": unseen / max(1, area),
        "dark_share": darkened / max(1, area),
        "f1_mean": float(f1.mean()),
        "f1_worst": float(f1.min()),
        "f1_spread": float(f1.std()),
        "distinct_gap": gap,
        "distinct_iou": other_iou,
        "at_bounds": float(np.max(np.abs(x) / np.where(width > 0, width, 1.0))),
        "empty_frames": float(sum(1 for v in per_frame.values() if v["area_px"] == 0) / len(per_frame)),
    }
    return checks, per_frame


def judge(checks: dict[str, float]) -> tuple[Verdict, tuple[str, ...]]:
    """The verdict and its reasons from the checks (thresholds: docs/calibration.md)."""
    failed: list[str] = []
    doubtful: list[str] = []
    if checks["out_of_view_share"] > 0.3:
        failed.append(
            f"{checks['out_of_view_share']:.0%} of the projected tool lies on pixels that show nothing "
            "(a black border or a dark corner)"
        )
    if checks["outline_contrast"] < 1.1:
        failed.append(f"the projected outlines lie on no image edge (contrast {checks['outline_contrast']:.2f})")
    if checks["distinct_gap"] < 0.02:
        doubtful.append(
            f"another pose that draws something else scored nearly as well (gap {checks['distinct_gap']:.3f})"
        )
    if failed:
        return "failed", tuple(failed + doubtful)
    if doubtful:
        return "doubtful", tuple(doubtful)
    return "ok", ()


def assess_problem(
    problem: Problem, labels: dict[int, Mask], x: Array, trace: Sequence[TraceEntry], config: CalibrationConfig
) -> CalibrationQuality:
    """The verdict on the pose `x` of the problem (`labels`: its masks on the raw grid)."""
    T = problem.transform(x)
    cost = PaperCost(problem, config.judge_cost, config.workers)
    try:
        frame_f1 = cost.frame_scores(T)
    finally:
        cost.close()
    checks, frames = evidence(problem, labels, T, x, trace, frame_f1)
    verdict, reasons = judge(checks)
    return CalibrationQuality(verdict, reasons, checks, frames)

"""Configuration and results of a calibration."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from numpy.typing import NDArray

from ..field_of_view import FieldOfView

if TYPE_CHECKING:
    from ._quality import CalibrationQuality

Array = NDArray[np.float64]
Method = Literal["robust", "paper"]


@dataclass(frozen=True)
class PaperCostConfig:
    """The GrabCut F'1 cost. Defaults are the paper's: full resolution, whole frame, 5 iterations."""

    scale: float = 1.0
    grabcut_iterations: int = 5
    crop_margin_px: int | None = None


@dataclass(frozen=True)
class MapsConfig:
    """The robust method's label-free maps and the probes that score a pose on them.

    The coarse search runs on frames reduced to `coarse_scale`, the refinement to
    `fine_scale`; the region score reads maps blurred by `coarse_blur_px`, the edge score
    probes `edge_px` inside and outside each projected edge. Every map is averaged with the
    motion map (tool-like and moving) at `motion_weight`, and the judge adds the motion
    contrast at the same weight. Lengths in `*_px` are full-resolution pixels."""

    coarse_scale: float = 0.25
    fine_scale: float = 0.5
    edge_px: float = 6.0
    coarse_blur_px: float = 8.0
    motion_weight: float = 1.0


@dataclass(frozen=True)
class SearchConfig:
    """The robust method's staged search, per round (`rounds`): `restarts` global
    branch-and-bound searches of `coarse_iterations` each, `local_starts` Nelder-Mead searches
    of `local_evaluations` from each one's best distinct poses, the `candidates` best distinct
    of those refined at the fine scale, and the previous round's
    `carried` best judged poses refined again. `channels_beside_lens`: the arms' bases
    (`base_pose`, the instrument channel exits) sit beside the lens, out of view, so poses
    that show one are rejected; switch it off for robots whose tool entry can be in the image."""

    coarse_iterations: int = 3000
    restarts: int = 4
    local_starts: int = 8
    local_evaluations: int = 150
    candidates: int = 8
    rounds: int = 2
    carried: int = 2
    channels_beside_lens: bool = True


@dataclass(frozen=True)
class JudgeConfig:
    """The robust method's final choice: the `judged` best refined poses of each round, scored
    by the paper's F'1 with GrabCut shortcuts (`cost`: half resolution, cropped, 3 iterations;
    measured against the paper's full cost in bench/grabcut_shortcuts.py --judge) plus the
    motion contrast. A second opinion: of the judged poses within `second_opinion_margin` of the
    best judged score, the one whose outlines change colour on both sides most (the verdict's
    evidence) is T* when its share is `second_opinion_colour_step` or more above the best judged
    pose's and at least the verdict's `ok` level; the verdict is then at best `doubtful`. A
    margin of 0 switches it off."""

    judged: int = 3
    second_opinion_margin: float = 0.05
    second_opinion_colour_step: float = 0.10
    cost: PaperCostConfig = PaperCostConfig(scale=0.5, crop_margin_px=24, grabcut_iterations=3)


@dataclass(frozen=True)
class CorrectionsConfig:
    """How labellers' corrected frames anchor the calibration (docs/calibration.md).

    The anchor search covers `±anchor_rotation_deg` and `±anchor_translation_mm` about the
    guess (wider than the label-free box: a corrected frame tells where the arms are from
    anywhere in it) on the agreement of each arm's silhouette with its corrected mask at
    `anchor_scale` (IoU, minus `chamfer_weight` times a chamfer distance over the image
    diagonal): `anchor_restarts` branch-and-bound searches of `anchor_iterations` (one per
    core), Nelder-Mead of `anchor_local_evaluations` from each one's `anchor_local_starts`
    best distinct poses, the best two polished at twice the scale. The label-free search then
    runs in its usual box about the anchor, and the judge adds `judge_weight` times the mean
    per-arm IoU with the corrected masks."""

    anchor_rotation_deg: float = 35.0
    anchor_translation_mm: float = 40.0
    anchor_scale: float = 0.25
    anchor_iterations: int = 1500
    anchor_restarts: int = 2
    anchor_local_starts: int = 4
    anchor_local_evaluations: int = 200
    chamfer_weight: float = 1.0
    label_free_weight: float = 1.0
    judge_weight: float = 0.5


@dataclass(frozen=True)
class CalibrationConfig:
    """How to calibrate. `method="paper"` is the published recipe (GrabCut F'1 maximised by a
    stochastic branch-and-bound, `paper_cost`); `"robust"` (the default) is the staged search
    described in docs/calibration.md, configured by `maps`, `search` and `judge`.
    `iterations` is the branch-and-bound's: None takes the method's default (paper: 300;
    robust: `search.coarse_iterations` per restart). `refine`: the local refinement after the
    global search, of `refine_evaluations` at most. `workers`: processes (robust) or threads
    (paper's GrabCut) to use. `corrections`: how labellers' corrected frames, where given,
    anchor the search."""

    method: Method = "robust"
    iterations: int | None = None
    seed: int = 0
    refine: bool = True
    refine_evaluations: int = 250
    workers: int = 2
    paper_cost: PaperCostConfig = PaperCostConfig()
    maps: MapsConfig = MapsConfig()
    search: SearchConfig = SearchConfig()
    judge: JudgeConfig = JudgeConfig()
    corrections: CorrectionsConfig = CorrectionsConfig()


@dataclass(frozen=True)
class TraceEntry:
    """One evaluated pose: search stage, iteration, the pose's correction x (6,), its score
    and the best score so far in that stage."""

    stage: str
    iteration: int
    x: tuple[float, ...]
    score: float
    best: float


@dataclass(frozen=True)
class CalibrationProgress:
    stage: str
    iteration: int
    total: int
    best_score: float


ProgressCallback = Callable[[CalibrationProgress], None]


@dataclass(frozen=True)
class CalibrationResult:
    """T* and what it was found from. `score` is the mean F'1 of T* under the cost that chose
    it (robust: the judge's GrabCut shortcuts; paper: the configured cost); `f1_prime` the same.
    `labels` are 0/1 masks on the raw frame grid, keyed by 0-based frame index; `x` is T*'s
    correction of the guess about `pivot_cam`. `quality` is the verdict on T* from label-free
    evidence (`ok`, `doubtful`, `failed`, with reasons and the checks it rests on).
    `field_of_view` is the camera's, as the calibration used it: the description's, or the
    one the frames showed (`source` "detected"); None when the whole frame shows the scene.
    The labels lie inside it; training and segmentation keep to it. `corrections_used`: the
    indices of the labellers' corrected frames the calibration was anchored by (empty: it was
    label-free); `correction_agreement`: the mean per-arm IoU of T*'s projection with their
    masks (None without corrections)."""

    T_cam_robot: Array
    score: float
    f1_prime: float
    method: Method
    frames: tuple[int, ...]
    x: Array
    pivot_cam: Array
    trace: list[TraceEntry] = field(repr=False)
    labels: dict[int, NDArray[np.uint8]] = field(repr=False)
    elapsed_s: float = 0.0
    evaluations: int = 0
    quality: CalibrationQuality | None = None
    field_of_view: FieldOfView | None = None
    corrections_used: tuple[int, ...] = ()
    correction_agreement: float | None = None

    def to_document(self) -> dict[str, Any]:
        """calibration.json: T*, the facts beside it, the verdict, the field of view, the
        corrections it was anchored by and the search's trace (the labels are written beside it)."""
        return {
            "T_cam_robot": self.T_cam_robot.tolist(),
            "score": float(self.score),
            "f1_prime": float(self.f1_prime),
            "method": self.method,
            "frames": [int(i) for i in self.frames],
            "pivot_mm": self.pivot_cam.tolist(),
            "correction": {"rotation_vector_rad": self.x[:3].tolist(), "translation_mm": self.x[3:].tolist()},
            "elapsed_s": round(float(self.elapsed_s), 3),
            "evaluations": int(self.evaluations),
            "quality": self.quality.to_dict() if self.quality is not None else None,
            "field_of_view": self.field_of_view.to_dict() if self.field_of_view is not None else None,
            "corrections_used": [int(i) for i in self.corrections_used],
            "correction_agreement": (
                float(self.correction_agreement) if self.correction_agreement is not None else None
            ),
            "trace": [
                {"stage": t.stage, "iteration": t.iteration, "score": t.score, "best": t.best, "x": list(t.x)}
                for t in self.trace
            ],
        }

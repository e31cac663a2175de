"""Which frames a labeller should correct next.

Each segmented frame gets a `FrameDoubt` from two label-free signs that the network is wrong
there: its own uncertainty, and its disagreement with the projection of the arms at T*. The
network and the projection err in different ways (the projection where the arm bends off
the model, the network where the image misleads it), so where they part one of them is
wrong, and a labeller's mask settles which. `usefulness` ranks the frames by the sign that
measured the better one (the uncertainty; the disagreement breaks ties), and `suggest_frames`
picks the most useful frames spread over the video: neighbouring frames look alike, and a
second correction beside the first teaches the network little more.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._checks import check_probability
from .errors import SstsError

# Pixels below this tool probability (`frame_doubt`: posterior), and outside the mask, count as
# plainly background.
CONTESTED_PROBABILITY = 0.05
# The default minimum gap between suggested frames: this fraction of the span the candidate
# frames cover, divided by the number asked for (so the suggestions cannot all fit in one
# half of the video's span, and a bad stretch gives one suggestion, not all of them).
GAP_FRACTION = 0.5


@dataclass(frozen=True)
class FrameDoubt:
    """How doubtful one segmented frame is, both in [0, 1] (0: no doubt).

    Attributes:
        uncertainty: the network's mean binary entropy (bits) over the frame's contested
            pixels (those of its mask and those with a tool posterior of 5% or more), its
            probability first mapped to a posterior whose 1/2 is the decision threshold.
        disagreement: 1 - IoU of the network's tool mask and the projection at T*; 0 when
            both are empty, or when no projection was given.
    """

    uncertainty: float
    disagreement: float

    def __post_init__(self) -> None:
        for name in ("uncertainty", "disagreement"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise SstsError(f"a frame's {name} must be in [0, 1], got {value}")

    def to_dict(self) -> dict[str, float]:
        return {"uncertainty": self.uncertainty, "disagreement": self.disagreement}

    @classmethod
    def from_dict(cls, data: Mapping[str, float]) -> FrameDoubt:
        """The doubt of `to_dict`.

        Raises:
            SstsError: a value missing or outside [0, 1].
        """
        try:
            return cls(float(data["uncertainty"]), float(data["disagreement"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise SstsError(f"a frame's doubt needs numbers 'uncertainty' and 'disagreement', got {data!r}") from exc


def frame_doubt(
    probability: NDArray[np.float32],
    tool: NDArray[np.bool_],
    projection: NDArray[np.bool_] | None,
    threshold: float = 0.5,
) -> FrameDoubt:
    """A frame's doubt from the network's output and the projection at T*.

    Args:
        probability: the network's tool probability (H, W) in [0, 1].
        tool: the frame's tool mask (H, W), as segmentation gave it (after a CRF or arm
            regions, if those ran).
        projection: the arms' projection at T* from the frame's joints (H, W), nonzero =
            tool; None where there is none (no joint values): the disagreement is then 0.
        threshold: the probability from which the network calls a pixel tool (the
            checkpoint's): a network trained with tool pixels weighed delta times is even
            at delta / (delta + 1), not at 0.5, and the entropy is taken about that point.

    Raises:
        SstsError: maps of different shapes, or a probability outside [0, 1].
    """
    check_probability(probability)
    tool = np.asarray(tool) != 0
    if tool.shape != probability.shape or (projection is not None and projection.shape != probability.shape):
        shown = None if projection is None else projection.shape
        raise SstsError(
            f"probability {probability.shape}, tool {tool.shape} and projection {shown} must share the frame's grid"
        )
    if not 0 < threshold < 1:
        raise SstsError(f"threshold must be in (0, 1), got {threshold}")
    return FrameDoubt(_uncertainty(probability, tool, threshold),
                      0.0 if projection is None else 1.0 - _iou(tool, np.asarray(projection) != 0))


def usefulness(doubt: FrameDoubt) -> float:
    """How much a correction of the frame would help, in [0, 1]: the network's uncertainty.

    Measured against the network's true error per frame (1 - IoU with the ground truth, over
    a generated in-vivo-like video, docs/benchmarks.md), the uncertainty ranks the frames
    best (Spearman 0.68), the disagreement worse (0.48): where the arm bends off the
    kinematic model the projection is wrong and the network right. Every mix of the two
    ranked worse than the uncertainty alone (0.9 u + 0.1 d: 0.63; 1 - (1 - u)(1 - d): 0.49),
    so the disagreement only breaks ties (`suggest_frames`) and explains (`Suggestion.reason`)."""
    return doubt.uncertainty


@dataclass(frozen=True)
class Suggestion:
    """A frame to correct: its index, its `usefulness`, and why, in words."""

    frame: int
    usefulness: float
    reason: str


def suggest_frames(
    doubts: Mapping[int, FrameDoubt],
    count: int,
    exclude: Collection[int] = (),
    min_gap: int | None = None,
) -> list[Suggestion]:
    """The `count` most useful frames, spread over the video, most useful first.

    Greedy: frames in order of usefulness (ties: the larger disagreement, then the earlier
    frame), each taken when it is at
    least `min_gap` frames from every frame taken and every excluded one. The default gap is
    GAP_FRACTION x the span of the candidate frames / `count`. When the gap leaves fewer
    than `count` frames, it is halved and the greedy goes on, down to a gap of 1.

    Args:
        doubts: frame index -> its doubt (`frame_doubt`), for the frames segmented.
        count: how many frames to suggest (fewer when fewer candidates remain).
        exclude: frames never to suggest: those already corrected. Suggestions keep the gap
            from them too (a correction beside one already made teaches little new).
        min_gap: frames between two suggestions, at least 1; None: the default above.

    Raises:
        SstsError: a negative count or a gap below 1.
    """
    if count < 0:
        raise SstsError(f"count must be 0 or more, got {count}")
    if min_gap is not None and min_gap < 1:
        raise SstsError(f"min_gap must be at least 1 frame, got {min_gap}")
    excluded = set(exclude)
    def rank(i: int) -> tuple[float, float, int]:
        return (-usefulness(doubts[i]), -doubts[i].disagreement, i)

    candidates = sorted((i for i in doubts if i not in excluded), key=rank)
    if count == 0 or not candidates:
        return []
    if min_gap is None:
        span = max(candidates) - min(candidates) + 1
        min_gap = max(1, math.floor(GAP_FRACTION * span / count))
    chosen: list[int] = []
    gap = min_gap
    while True:
        for i in candidates:
            if len(chosen) == count:
                break
            if i not in chosen and all(abs(i - j) >= gap for j in (*chosen, *excluded)):
                chosen.append(i)
        if len(chosen) == min(count, len(candidates)) or gap == 1:
            break
        gap = max(1, gap // 2)
    chosen.sort(key=rank)
    return [Suggestion(i, usefulness(doubts[i]), _reason(doubts[i])) for i in chosen]


def _reason(doubt: FrameDoubt) -> str:
    agreement = f"IoU {1.0 - doubt.disagreement:.2f}"
    unsure = f"uncertainty {doubt.uncertainty:.2f}"
    if doubt.disagreement >= doubt.uncertainty:
        return f"network and projection disagree ({agreement}); {unsure}"
    return f"the network is unsure ({unsure}); its mask and the projection: {agreement}"


def _uncertainty(probability: NDArray[np.float32], tool: NDArray[np.bool_], threshold: float) -> float:
    p = probability.astype(np.float64)
    # The odds divided by the threshold's: the threshold becomes 1/2, the peak of the entropy.
    q = p * (1.0 - threshold) / (p * (1.0 - threshold) + (1.0 - p) * threshold)
    # Contested on the posterior, not the raw probability: at threshold 0.75 a raw 0.05 is a
    # posterior of 0.017, and that faint halo over the tissue flattened every frame's score
    # (Spearman with the frame's error 0.48 against 0.68, docs/benchmarks.md).
    contested = tool | (q >= CONTESTED_PROBABILITY)
    if not contested.any():
        return 0.0
    entropy = -(_x_log2_x(q[contested]) + _x_log2_x(1.0 - q[contested]))
    return float(np.clip(entropy.mean(), 0.0, 1.0))


def _x_log2_x(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """x log2(x), 0 at x = 0 (its limit)."""
    out: NDArray[np.float64] = x * np.log2(np.where(x > 0, x, 1.0))
    return out


def _iou(a: NDArray[np.bool_], b: NDArray[np.bool_]) -> float:
    union = np.count_nonzero(a | b)
    return 1.0 if union == 0 else float(np.count_nonzero(a & b) / union)

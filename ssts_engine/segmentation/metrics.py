"""Binary tool-segmentation metrics of the paper's Table II and its ROC curve (Fig. 6).

Accuracy, IoU (Jaccard index of the tool class), recall and precision are *pooled*: the
confusion counts of all counted pixels of all frames are summed first and the ratios taken
once, so large frames weigh more and a frame without tool does not count as a perfect
score. `mean_iou` is the other common convention, the mean of the per-frame IoUs.

Conventions for empty denominators (a ratio of nothing is perfect): IoU is 1 when neither
the truth nor the prediction has a tool pixel, recall is 1 when the truth has none,
precision 1 when the prediction has none, accuracy 1 when no pixel is counted. The ROC AUC
needs both classes in the truth: it is None otherwise.

The ROC AUC is exact for the scores after quantisation: the scores are histogrammed in
`bins` bins uniform in logit over p in [1e-7, 1 - 1e-7] (fine near 0 and 1 where a
confident network puts most pixels), and a tool pixel and a background pixel in the same
bin count as a tie (half), as in the Mann-Whitney U statistic. Memory stays at two
histograms whatever the number of frames. A hard 0/1 mask is its own score: its AUC is
(recall + specificity) / 2.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._checks import check_binary_mask, check_probability, check_same_grid
from ..errors import SstsError

FloatArray = NDArray[np.float64]

_P_MIN = 1e-7  # float32 resolves 1 - p only down to ~6e-8: finer logit bins would stay empty
_LOGIT_MAX = math.log((1.0 - _P_MIN) / _P_MIN)


def _ratio(num: int, den: int) -> float:
    return 1.0 if den == 0 else num / den


@dataclass(frozen=True)
class ConfusionCounts:
    """Pixel counts of one frame or of several pooled; tool is the positive class."""

    tp: int
    fp: int
    fn: int
    tn: int

    def __add__(self, other: ConfusionCounts) -> ConfusionCounts:
        return ConfusionCounts(self.tp + other.tp, self.fp + other.fp, self.fn + other.fn, self.tn + other.tn)

    @property
    def total(self) -> int:
        return self.tp + self.fp + self.fn + self.tn

    @property
    def accuracy(self) -> float:
        return _ratio(self.tp + self.tn, self.total)

    @property
    def iou(self) -> float:
        return _ratio(self.tp, self.tp + self.fp + self.fn)

    @property
    def recall(self) -> float:
        return _ratio(self.tp, self.tp + self.fn)

    @property
    def precision(self) -> float:
        return _ratio(self.tp, self.tp + self.fp)


@dataclass(frozen=True, eq=False)  # arrays have no single truth value: compare by identity
class RocCurve:
    """ROC points from the strictest threshold to the loosest, (0, 0) first and (1, 1) last.

    Point i predicts tool where score >= thresholds[i] (thresholds[0] is +inf); only the
    thresholds at which a point moves are kept.
    """

    fpr: FloatArray
    tpr: FloatArray
    thresholds: FloatArray
    auc: float


@dataclass(frozen=True)
class SegmentationMetrics:
    """Metrics over `frames` frames: pooled ratios, the mean per-frame IoU, the ROC.

    `per_frame` keeps each frame's counts, in the order the frames were added.
    """

    frames: int
    accuracy: float
    iou: float
    mean_iou: float
    recall: float
    precision: float
    roc_auc: float | None
    roc: RocCurve | None
    counts: ConfusionCounts
    per_frame: tuple[ConfusionCounts, ...]


def confusion_counts(
    truth: NDArray[Any], prediction: NDArray[Any], ignore: NDArray[np.bool_] | None = None
) -> ConfusionCounts:
    """Counts of a 0/1 prediction against a 0/1 truth (both (H, W)), leaving out `ignore`d pixels."""
    check_binary_mask(truth, "truth")
    check_binary_mask(prediction, "prediction")
    check_same_grid(prediction, truth.shape, "prediction", "truth")
    return _confusion(truth.astype(bool), prediction.astype(bool), _counted(truth, ignore))


def _confusion(truth: NDArray[np.bool_], prediction: NDArray[np.bool_], counted: NDArray[np.bool_]) -> ConfusionCounts:
    y = truth & counted
    h = prediction & counted
    tp = int(np.count_nonzero(y & h))
    fp = int(np.count_nonzero(h & ~y))
    fn = int(np.count_nonzero(y & ~h))
    return ConfusionCounts(tp, fp, fn, int(np.count_nonzero(counted)) - tp - fp - fn)


def _counted(truth: NDArray[Any], ignore: NDArray[np.bool_] | None) -> NDArray[np.bool_]:
    if ignore is None:
        return np.ones(truth.shape, bool)
    check_binary_mask(ignore, "ignore")
    check_same_grid(ignore, truth.shape, "ignore", "truth")
    return ~ignore.astype(bool)


class MetricsAccumulator:
    """Accumulates frames one at a time; `result()` gives the metrics so far.

    Args:
        threshold: A pixel is predicted tool where its score exceeds it (0.5 is the argmax
            of two classes, ties to background).
        bins: Histogram bins of the scores for the ROC (see the module docstring).
    """

    def __init__(self, threshold: float = 0.5, bins: int = 1 << 16) -> None:
        if not 0 <= threshold < 1:
            raise SstsError(f"threshold must be in [0, 1), got {threshold}")
        if bins < 2:
            raise SstsError(f"bins must be at least 2, got {bins}")
        self.threshold = threshold
        self.bins = bins
        self._per_frame: list[ConfusionCounts] = []
        self._tool_hist = np.zeros(bins, np.int64)
        self._background_hist = np.zeros(bins, np.int64)

    def add(self, truth: NDArray[Any], score: NDArray[Any], ignore: NDArray[np.bool_] | None = None) -> ConfusionCounts:
        """Adds one frame and returns its counts.

        Args:
            truth: Ground-truth tool mask (H, W), 0/1 of bool or integer dtype.
            score: Tool probability (H, W) float in [0, 1], or a hard 0/1 mask.
            ignore: Pixels left out of every metric (H, W), e.g. a second instrument the
                truth does not label, as in the paper.
        """
        check_binary_mask(truth, "truth")
        if np.issubdtype(score.dtype, np.floating):
            check_probability(score, "score")
        else:
            check_binary_mask(score, "score")
        check_same_grid(score, truth.shape, "score", "truth")
        counted = _counted(truth, ignore)
        score_f = score.astype(np.float64)
        y = truth.astype(bool)
        counts = _confusion(y, score_f > self.threshold, counted)
        b = self._bin(score_f[counted])
        tool = y[counted]
        self._tool_hist += np.bincount(b[tool], minlength=self.bins)
        self._background_hist += np.bincount(b[~tool], minlength=self.bins)
        self._per_frame.append(counts)
        return counts

    def _bin(self, p: FloatArray) -> NDArray[np.intp]:
        p = np.clip(p, _P_MIN, 1.0 - _P_MIN)
        z = np.log(p) - np.log1p(-p)
        b = np.floor((z + _LOGIT_MAX) * (self.bins / (2.0 * _LOGIT_MAX))).astype(np.intp)
        return np.clip(b, 0, self.bins - 1)

    def _bin_threshold(self, b: NDArray[np.intp]) -> FloatArray:
        z = -_LOGIT_MAX + b * (2.0 * _LOGIT_MAX / self.bins)
        return np.where(b == 0, 0.0, 1.0 / (1.0 + np.exp(-z)))

    @property
    def frames(self) -> int:
        return len(self._per_frame)

    def roc_curve(self) -> RocCurve | None:
        """The pooled ROC, or None while the truth lacks tool or background pixels."""
        positives = int(self._tool_hist.sum())
        negatives = int(self._background_hist.sum())
        if positives == 0 or negatives == 0:
            return None
        occupied = np.flatnonzero((self._tool_hist + self._background_hist) > 0)[::-1]  # strictest first
        pos = self._tool_hist[occupied].astype(np.float64)
        neg = self._background_hist[occupied].astype(np.float64)
        tp = np.concatenate([[0.0], np.cumsum(pos)])
        fp = np.concatenate([[0.0], np.cumsum(neg)])
        # Mann-Whitney: each background pixel ranks below the tool pixels of higher bins and ties
        # with those of its own; this is also the trapezoidal area under the points.
        auc = float(np.sum(neg * (tp[:-1] + 0.5 * pos)) / (positives * negatives))
        thresholds = np.concatenate([[np.inf], self._bin_threshold(occupied)])
        return RocCurve(fpr=fp / negatives, tpr=tp / positives, thresholds=thresholds, auc=auc)

    def result(self) -> SegmentationMetrics:
        if not self._per_frame:
            raise SstsError("no frames to evaluate: add at least one frame")
        pooled = sum(self._per_frame[1:], self._per_frame[0])
        roc = self.roc_curve()
        return SegmentationMetrics(
            frames=self.frames,
            accuracy=pooled.accuracy,
            iou=pooled.iou,
            mean_iou=float(np.mean([c.iou for c in self._per_frame])),
            recall=pooled.recall,
            precision=pooled.precision,
            roc_auc=None if roc is None else roc.auc,
            roc=roc,
            counts=pooled,
            per_frame=tuple(self._per_frame),
        )


def evaluate(
    truths: Iterable[NDArray[Any]],
    scores: Iterable[NDArray[Any]],
    ignores: Sequence[NDArray[np.bool_] | None] | None = None,
    threshold: float = 0.5,
) -> SegmentationMetrics:
    """Metrics of paired frames: truths (H, W) 0/1, scores (H, W) probabilities or 0/1 masks.

    Frames may differ in size from pair to pair. See `MetricsAccumulator.add`.
    """
    acc = MetricsAccumulator(threshold)
    truth_list, score_list = list(truths), list(scores)
    if len(truth_list) != len(score_list):
        raise SstsError(f"got {len(truth_list)} truth masks but {len(score_list)} scores: pass one score per truth")
    if ignores is not None and len(ignores) != len(truth_list):
        raise SstsError(f"got {len(ignores)} ignore masks for {len(truth_list)} frames: pass one per frame (or None)")
    for i, (truth, score) in enumerate(zip(truth_list, score_list, strict=True)):
        acc.add(truth, score, None if ignores is None else ignores[i])
    return acc.result()

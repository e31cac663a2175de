import tracemalloc

import numpy as np
import pytest

from ssts_engine.errors import SstsError
from ssts_engine.segmentation import ConfusionCounts, MetricsAccumulator, confusion_counts, evaluate


def _mann_whitney_auc(truth: np.ndarray, score: np.ndarray) -> float:
    """P(tool score > background score) + P(tie) / 2, over every pair: the reference."""
    pos = score[truth.astype(bool)].ravel()
    neg = score[~truth.astype(bool)].ravel()
    greater = (pos[:, None] > neg[None, :]).sum()
    ties = (pos[:, None] == neg[None, :]).sum()
    return (greater + 0.5 * ties) / (len(pos) * len(neg))


def _square(shape, rows, cols) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    m[rows[0] : rows[1], cols[0] : cols[1]] = 1
    return m


def test_counts_against_hand_count():
    truth = _square((10, 10), (2, 6), (2, 6))  # 16 px
    prediction = _square((10, 10), (3, 7), (2, 6))  # 12 overlap, 4 false positives, 4 misses
    c = confusion_counts(truth, prediction)
    assert c == ConfusionCounts(tp=12, fp=4, fn=4, tn=80)
    assert c.accuracy == pytest.approx(92 / 100)
    assert c.iou == pytest.approx(12 / 20)
    assert c.recall == pytest.approx(12 / 16)
    assert c.precision == pytest.approx(12 / 16)


def test_ignored_pixels_count_nowhere():
    truth = _square((10, 10), (2, 6), (2, 6))
    prediction = _square((10, 10), (3, 7), (2, 6))
    ignore = np.zeros((10, 10), bool)
    ignore[6, :] = True  # the 4 false positives of row 6, and 6 true negatives
    assert confusion_counts(truth, prediction, ignore) == ConfusionCounts(tp=12, fp=0, fn=4, tn=74)


def test_pooled_and_mean_iou_differ_as_computed_by_hand():
    big_truth = _square((10, 10), (0, 10), (0, 5))  # 50 px, predicted 40 of them
    big_pred = _square((10, 10), (0, 8), (0, 5))
    small_truth = _square((10, 10), (0, 2), (0, 2))  # 4 px, predicted 2 of them and 2 wrong
    small_pred = _square((10, 10), (0, 2), (1, 3))
    m = evaluate([big_truth, small_truth], [big_pred, small_pred])
    assert m.frames == 2
    assert m.counts == ConfusionCounts(tp=42, fp=2, fn=12, tn=144)
    assert m.iou == pytest.approx(42 / 56)
    assert m.mean_iou == pytest.approx((40 / 50 + 2 / 6) / 2)
    assert m.accuracy == pytest.approx(186 / 200)
    assert m.recall == pytest.approx(42 / 54)
    assert m.precision == pytest.approx(42 / 44)
    assert [c.tp for c in m.per_frame] == [40, 2]


def test_empty_frames_follow_the_documented_conventions():
    empty = np.zeros((8, 8), np.uint8)
    m = evaluate([empty], [empty])
    assert (m.iou, m.mean_iou, m.recall, m.precision, m.accuracy) == (1.0, 1.0, 1.0, 1.0, 1.0)
    assert m.roc_auc is None and m.roc is None
    # A frame without tool but with a false alarm scores IoU 0, and pulls the mean down.
    alarm = _square((8, 8), (0, 1), (0, 1))
    tool = _square((8, 8), (2, 6), (2, 6))
    m = evaluate([empty, empty, tool], [empty, alarm, tool])
    assert m.mean_iou == pytest.approx((1.0 + 0.0 + 1.0) / 3)
    assert m.iou == pytest.approx(16 / 17)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_auc_equals_pairwise_mann_whitney(seed):
    rng = np.random.default_rng(seed)
    truth = (rng.random((12, 15)) < 0.3).astype(np.uint8)
    # Scores on a 0.01 grid: many ties, and every one must count half.
    score = np.round(np.clip(0.3 * truth + rng.random((12, 15)) * 0.7, 0, 1), 2).astype(np.float32)
    m = evaluate([truth], [score])
    assert m.roc_auc == pytest.approx(_mann_whitney_auc(truth, score), abs=1e-12)


def test_auc_pools_frames_as_one_set_of_pixels():
    rng = np.random.default_rng(3)
    truths = [(rng.random((9, 11)) < 0.4).astype(np.uint8) for _ in range(3)]
    scores = [np.round(rng.random((9, 11)), 3).astype(np.float32) for _ in truths]
    m = evaluate(truths, scores)
    reference = _mann_whitney_auc(
        np.concatenate([t.ravel() for t in truths]), np.concatenate([s.ravel() for s in scores])
    )
    assert m.roc_auc == pytest.approx(reference, abs=1e-12)


def test_auc_resolves_scores_a_network_saturates():
    # Tool at 1 - 1e-6, background at 1 - 1e-5: uniform 1/1024 bins would call this a tie (0.5).
    truth = _square((6, 6), (0, 3), (0, 6))
    score = np.where(truth.astype(bool), 1 - 1e-6, 1 - 1e-5).astype(np.float64)
    assert evaluate([truth], [score]).roc_auc == pytest.approx(1.0)


def test_hard_mask_auc_is_balanced_accuracy_and_its_curve_has_one_corner():
    truth = _square((10, 10), (2, 6), (2, 6))
    prediction = _square((10, 10), (3, 7), (2, 6))
    m = evaluate([truth], [prediction])
    recall, specificity = 12 / 16, 80 / 84
    assert m.roc_auc == pytest.approx((recall + specificity) / 2)
    assert m.roc is not None
    np.testing.assert_allclose(m.roc.fpr, [0, 4 / 84, 1])
    np.testing.assert_allclose(m.roc.tpr, [0, recall, 1])
    assert m.roc.thresholds[0] == np.inf


def test_roc_curve_is_monotone_and_matches_thresholded_counts():
    rng = np.random.default_rng(4)
    truth = (rng.random((40, 50)) < 0.2).astype(np.uint8)
    score = np.clip(0.35 * truth + rng.random((40, 50)) * 0.65, 0, 1).astype(np.float32)
    m = evaluate([truth], [score])
    roc = m.roc
    assert roc is not None
    assert (roc.fpr[0], roc.tpr[0], roc.fpr[-1], roc.tpr[-1]) == (0.0, 0.0, 1.0, 1.0)
    assert np.all(np.diff(roc.fpr) >= 0) and np.all(np.diff(roc.tpr) >= 0)
    assert np.all(np.diff(roc.thresholds) < 0)
    # Point i predicts tool where score >= thresholds[i]: check one point in the middle by counting.
    i = len(roc.fpr) // 2
    predicted = score >= roc.thresholds[i]
    tool = truth.astype(bool)
    assert roc.tpr[i] == pytest.approx(np.count_nonzero(predicted & tool) / np.count_nonzero(tool))
    assert roc.fpr[i] == pytest.approx(np.count_nonzero(predicted & ~tool) / np.count_nonzero(~tool))
    assert roc.auc == pytest.approx(np.trapezoid(roc.tpr, roc.fpr))


def test_threshold_sets_the_hard_prediction():
    truth = np.array([[1, 1, 0, 0]], np.uint8)
    score = np.array([[0.9, 0.5, 0.5, 0.1]], np.float32)
    assert evaluate([truth], [score]).counts == ConfusionCounts(tp=1, fp=0, fn=1, tn=2)  # 0.5 is background
    assert evaluate([truth], [score], threshold=0.4).counts == ConfusionCounts(tp=2, fp=1, fn=0, tn=1)


def test_thirty_full_frames_accumulate_within_bounded_memory():
    rng = np.random.default_rng(5)
    truth = _square((570, 760), (250, 320), (100, 760))
    acc = MetricsAccumulator()
    tracemalloc.start()
    try:
        for _ in range(30):
            acc.add(truth, rng.random((570, 760), dtype=np.float32))
        kept, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # Keeping the scores would take 30 x 1.7 MB; the histograms take 1 MB.
    assert kept < 4e6
    m = acc.result()
    assert m.frames == 30 and m.counts.total == 30 * 570 * 760
    assert m.roc_auc == pytest.approx(0.5, abs=0.01)


def test_accumulation_is_deterministic_and_order_free_for_pooled_values():
    rng = np.random.default_rng(6)
    truths = [(rng.random((20, 20)) < 0.3).astype(np.uint8) for _ in range(3)]
    scores = [rng.random((20, 20)).astype(np.float32) for _ in truths]
    a = evaluate(truths, scores)
    b = evaluate(truths[::-1], scores[::-1])
    assert (a.iou, a.accuracy, a.roc_auc) == (b.iou, b.accuracy, b.roc_auc)
    assert evaluate(truths, scores).roc_auc == a.roc_auc


@pytest.mark.parametrize(
    ("truth", "score", "match"),
    [
        (np.zeros((4, 4), np.uint8), np.zeros((4, 5), np.float32), r"expected shape \(4, 4\)"),
        (np.full((4, 4), 255, np.uint8), np.zeros((4, 4), np.float32), "mask > 0"),
        (np.zeros((4, 4), np.float32), np.zeros((4, 4), np.float32), "bool or integer"),
        (np.zeros((4, 4, 1), np.uint8), np.zeros((4, 4, 1), np.float32), "2-D"),
        (np.zeros((4, 4), np.uint8), np.full((4, 4), 1.5, np.float32), r"\[0, 1\]"),
        (np.zeros((4, 4), np.uint8), np.full((4, 4), 255, np.uint8), "values 0 and 1"),
    ],
)
def test_bad_inputs_say_what_is_wrong(truth, score, match):
    with pytest.raises(SstsError, match=match):
        evaluate([truth], [score])


def test_bad_call_shapes_are_refused():
    m = np.zeros((4, 4), np.uint8)
    with pytest.raises(SstsError, match="one score per truth"):
        evaluate([m, m], [m])
    with pytest.raises(SstsError, match="at least one frame"):
        evaluate([], [])
    with pytest.raises(SstsError, match="ignore"):
        evaluate([m], [m], ignores=[np.zeros((3, 3), bool)])
    with pytest.raises(SstsError, match="threshold"):
        MetricsAccumulator(threshold=1.0)

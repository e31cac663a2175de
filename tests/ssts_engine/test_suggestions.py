"""Which frame to correct next: doubt values on constructed maps against closed forms, the
usefulness score, and the suggestions' spread, exclusion and order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ssts_engine.errors import SstsError
from ssts_engine.suggestions import FrameDoubt, Suggestion, frame_doubt, suggest_frames, usefulness


def binary_entropy(q: float) -> float:
    return -(q * math.log2(q) + (1 - q) * math.log2(1 - q))


# ----------------------------------------------------------------------------- doubt


def test_a_sure_network_that_agrees_with_the_projection_has_no_doubt() -> None:
    probability = np.zeros((20, 30), np.float32)
    probability[5:10, 5:25] = 1.0
    tool = probability >= 0.5
    assert frame_doubt(probability, tool, tool.copy()) == FrameDoubt(0.0, 0.0)
    # Nothing anywhere: no doubt either (the IoU of two empty masks is 1).
    empty = np.zeros((20, 30), np.float32)
    assert frame_doubt(empty, empty > 0, empty > 0) == FrameDoubt(0.0, 0.0)


def test_uncertainty_is_the_mean_entropy_over_the_contested_pixels() -> None:
    probability = np.zeros((10, 10), np.float32)
    probability[0, :4] = 0.5  # at the threshold: one bit each
    probability[1, :4] = 0.9
    probability[2, :2] = 1.0  # sure tool: no entropy, but contested (in the mask)
    tool = probability >= 0.5
    expected = (4 * 1.0 + 4 * binary_entropy(0.9) + 2 * 0.0) / 10  # the plain background is left out
    assert frame_doubt(probability, tool, None).uncertainty == pytest.approx(expected, rel=1e-6)


def test_uncertainty_is_taken_about_the_decision_threshold() -> None:
    # A network trained with tool pixels weighed 3 times is even at 0.75: its 0.75 is one bit.
    probability = np.full((4, 4), 0.75, np.float32)
    assert frame_doubt(probability, probability >= 0.75, None, threshold=0.75).uncertainty == pytest.approx(1.0)
    # Its 0.5 is odds 1/3 of the even posterior: a posterior of 1/4.
    half = np.full((4, 4), 0.5, np.float32)
    got = frame_doubt(half, half >= 0.75, None, threshold=0.75).uncertainty
    assert got == pytest.approx(binary_entropy(0.25), rel=1e-6)


def test_a_faint_halo_below_a_posterior_of_5_percent_is_not_contested() -> None:
    probability = np.zeros((10, 10), np.float32)
    probability[0, :] = 1.0  # a sure tool
    probability[1:3, :] = 0.1  # at threshold 0.75 a posterior of 0.025 / 0.7 = 0.036: plain background
    tool = probability >= 0.75
    assert frame_doubt(probability, tool, None, threshold=0.75).uncertainty == pytest.approx(0.0, abs=1e-9)
    # At threshold 0.5 the same halo is a posterior of 0.1, contested.
    expected = 20 * binary_entropy(0.1) / 30
    assert frame_doubt(probability, tool, None, threshold=0.5).uncertainty == pytest.approx(expected, rel=1e-6)


def test_disagreement_is_one_minus_the_iou_with_the_projection() -> None:
    probability = np.zeros((20, 20), np.float32)
    probability[0:10, 0:4] = 1.0  # 40 tool pixels
    projection = np.zeros((20, 20), bool)
    projection[0:10, 2:6] = True  # 40 pixels, 20 shared: IoU 20 / 60
    doubt = frame_doubt(probability, probability >= 0.5, projection)
    assert doubt.disagreement == pytest.approx(1 - 20 / 60)
    # No projection (no joints for the frame): no evidence of disagreement.
    assert frame_doubt(probability, probability >= 0.5, None).disagreement == 0.0
    # A tool the projection does not show at all: full disagreement.
    assert frame_doubt(probability, probability >= 0.5, np.zeros((20, 20), bool)).disagreement == 1.0


def test_bad_maps_are_refused() -> None:
    probability = np.zeros((8, 8), np.float32)
    with pytest.raises(SstsError, match="share the frame's grid"):
        frame_doubt(probability, probability > 0, np.zeros((8, 9), bool))
    with pytest.raises(SstsError, match=r"\[0, 1\]"):
        frame_doubt(probability + 2, probability > 0, None)
    with pytest.raises(SstsError, match="threshold"):
        frame_doubt(probability, probability > 0, None, threshold=1.0)


def test_a_doubt_round_trips_and_is_checked() -> None:
    doubt = FrameDoubt(0.25, 0.5)
    assert FrameDoubt.from_dict(doubt.to_dict()) == doubt
    assert doubt.to_dict() == {"uncertainty": 0.25, "disagreement": 0.5}
    with pytest.raises(SstsError, match="disagreement must be in"):
        FrameDoubt(0.1, 1.5)
    with pytest.raises(SstsError, match="'uncertainty' and 'disagreement'"):
        FrameDoubt.from_dict({"uncertainty": 0.1})


# ----------------------------------------------------------------------------- usefulness


def test_usefulness_is_the_uncertainty_and_the_disagreement_breaks_ties() -> None:
    assert usefulness(FrameDoubt(0.0, 1.0)) == 0.0
    assert usefulness(FrameDoubt(0.4, 0.2)) == 0.4
    doubts = {3: FrameDoubt(0.5, 0.1), 7: FrameDoubt(0.5, 0.8), 9: FrameDoubt(0.6, 0.0)}
    assert [s.frame for s in suggest_frames(doubts, 3, min_gap=1)] == [9, 7, 3]


# ----------------------------------------------------------------------------- suggestions


def doubts_with_a_bad_stretch() -> dict[int, FrameDoubt]:
    """300 frames: a bad stretch at 100-110 (best at 105), two lesser peaks at 20 and 250."""
    doubts = {i: FrameDoubt(0.05, 0.05) for i in range(300)}
    for i in range(100, 111):
        doubts[i] = FrameDoubt(0.3, 0.9 - 0.01 * abs(i - 105))
    doubts[20] = FrameDoubt(0.2, 0.5)
    doubts[250] = FrameDoubt(0.1, 0.4)
    return doubts


def test_suggestions_are_spread_over_the_video() -> None:
    picks = suggest_frames(doubts_with_a_bad_stretch(), 3)
    assert [s.frame for s in picks] == [105, 20, 250]  # one of the bad stretch, not three
    assert all(isinstance(s, Suggestion) for s in picks)
    # Without a gap the three best frames are neighbours in the stretch.
    assert [s.frame for s in suggest_frames(doubts_with_a_bad_stretch(), 3, min_gap=1)] == [105, 104, 106]


def test_suggestions_come_most_useful_first_with_their_reasons() -> None:
    doubts = doubts_with_a_bad_stretch()
    picks = suggest_frames(doubts, 3)
    assert [s.usefulness for s in picks] == sorted((s.usefulness for s in picks), reverse=True)
    assert picks[0].usefulness == pytest.approx(usefulness(doubts[105]))
    assert picks[0].reason == "network and projection disagree (IoU 0.10); uncertainty 0.30"
    unsure = suggest_frames({0: FrameDoubt(0.6, 0.2)}, 1)[0]
    assert unsure.reason == "the network is unsure (uncertainty 0.60); its mask and the projection: IoU 0.80"


def test_corrected_frames_are_never_suggested_and_keep_the_gap() -> None:
    doubts = doubts_with_a_bad_stretch()
    picks = [s.frame for s in suggest_frames(doubts, 3, exclude=[105])]
    # The default gap here is 0.5 x 300 / 3 = 50 frames: the stretch around the corrected frame is left.
    assert 105 not in picks and all(abs(p - 105) >= 50 for p in picks)
    assert picks[:2] == [20, 250]


def test_a_gap_too_wide_is_halved_until_the_count_fits() -> None:
    doubts = {i: FrameDoubt(0.1 * (i % 7) / 7, 0.0) for i in range(40)}
    picks = suggest_frames(doubts, 5, min_gap=100)
    assert len(picks) == 5 and len({s.frame for s in picks}) == 5


def test_counts_and_ties() -> None:
    doubts = {i: FrameDoubt(0.5, 0.5) for i in (30, 10, 20)}
    # Ties go to the earlier frame; asking for more than there are gives them all.
    assert [s.frame for s in suggest_frames(doubts, 5, min_gap=1)] == [10, 20, 30]
    assert suggest_frames(doubts, 0) == []
    assert suggest_frames(doubts, 2, exclude=[10, 20, 30]) == []
    with pytest.raises(SstsError, match="count"):
        suggest_frames(doubts, -1)
    with pytest.raises(SstsError, match="min_gap"):
        suggest_frames(doubts, 1, min_gap=0)

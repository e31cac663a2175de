import itertools
import tracemalloc

import numpy as np
import pytest

from ssts_engine.errors import SstsError
from ssts_engine.frames import (
    MAX_FRAME_COUNT,
    MAX_SELECTION_CHARS,
    MAX_SELECTION_PARTS,
    check_frame_indices,
    default_calibration_frames,
    parse_frame_ranges,
    parse_frame_selection,
)


def test_lists_and_ranges():
    assert parse_frame_selection("0,7,14", 100) == [0, 7, 14]
    assert parse_frame_selection("3-5, 9", 100) == [3, 4, 5, 9]
    assert parse_frame_selection("5,5,1", 10) == [1, 5]


@pytest.mark.parametrize(
    ("text", "message"),
    [("a,b", "not an index"), ("9-3", "runs backwards"), ("", "selects no frame"), ("0,120", "outside")],
)
def test_bad_selections_say_what_is_wrong(text, message):
    with pytest.raises(SstsError, match=message):
        parse_frame_selection(text, 100)


def test_default_is_19_frames_in_the_first_fifth():
    picks = default_calibration_frames(300)
    assert len(picks) == 19 and picks[0] == 0 and picks[-1] == 59
    assert default_calibration_frames(10) == [0, 1]
    with pytest.raises(SstsError):
        default_calibration_frames(0)


def expanded(text: str) -> list[int]:
    """The reference: every part expanded, as a reader of the syntax would."""
    picked: set[int] = set()
    for part in filter(None, (p.strip() for p in text.split(","))):
        a, _, b = part.partition("-")
        picked.update(range(int(a), int(b or a) + 1))
    return sorted(picked)


def test_ranges_are_merged_and_agree_with_expanding_every_part():
    rng = np.random.default_rng(0)
    for _ in range(200):
        starts = rng.integers(0, 90, size=rng.integers(1, 8))
        parts = [f"{a}-{a + rng.integers(0, 10)}" if rng.random() < 0.5 else f"{a}" for a in starts]
        text = ",".join(parts)
        ranges = parse_frame_ranges(text, 100)
        assert [i for r in ranges for i in r] == expanded(text) == parse_frame_selection(text, 100)
        assert all(b.start > a.stop for a, b in itertools.pairwise(ranges))  # disjoint, not adjacent
    assert parse_frame_ranges("0-3,2-8,10,9", 100) == [range(0, 11)]


def test_a_huge_range_is_refused_before_anything_is_built():
    tracemalloc.start()
    try:
        with pytest.raises(SstsError, match=r"'0-3000000' is outside the video's 0-299"):
            parse_frame_selection("0-3000000", 300)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 100_000, f"{peak} bytes allocated to refuse a range"


def test_an_unknown_frame_count_checks_the_form_within_the_cap():
    assert parse_frame_ranges(f"0-{MAX_FRAME_COUNT - 1}", None) == [range(0, MAX_FRAME_COUNT)]
    with pytest.raises(SstsError, match=f"past the largest frame index, {MAX_FRAME_COUNT - 1}"):
        parse_frame_ranges(f"0-{MAX_FRAME_COUNT}", None)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("\u00b2", "not an index"),  # superscript two: isdigit() but not int()
        ("0-\u00b2", "not an index"),
        ("\u0663", "not an index"),  # Arabic-Indic three: int() reads it as 3
        ("\uff11", "not an index"),  # fullwidth one
        ("-3", "not an index"),
        ("3-", "not an index"),
        ("9" * 5000, "outside the video's 0-99"),  # past int()'s 4300 digits
        ("0-" + "9" * 5000, "outside the video's 0-99"),
        ("9" * 5000 + "-1", "runs backwards"),
        ("0," * MAX_SELECTION_PARTS, f"more than {MAX_SELECTION_PARTS} parts"),
        (" " * (MAX_SELECTION_CHARS + 1) + "0", "characters"),
    ],
    ids=[
        "superscript",
        "range-to-superscript",
        "arabic-indic",
        "fullwidth",
        "negative",
        "open",
        "5000-digits",
        "to-5000-digits",
        "from-5000-digits",
        "too-many-parts",
        "too-long",
    ],
)
def test_only_ascii_indices_of_bounded_size_and_count(text, message):
    with pytest.raises(SstsError, match=message):
        parse_frame_selection(text, 100)


def test_messages_quote_a_long_selection_shortened():
    with pytest.raises(SstsError) as caught:
        parse_frame_selection(",".join(["0"] * 1000 + ["500"]), 100)
    assert len(str(caught.value)) < 200


def test_frame_lists_are_checked_against_the_count():
    assert check_frame_indices([14, 0, 7, 7], 100) == [0, 7, 14]
    with pytest.raises(SstsError, match="frames 100, 120 are outside the video's 0-99"):
        check_frame_indices([0, 120, 100], 100)
    with pytest.raises(SstsError, match="selects no frame"):
        check_frame_indices([], 100)
    with pytest.raises(SstsError, match=f"more than {MAX_SELECTION_PARTS}"):
        check_frame_indices([0] * (MAX_SELECTION_PARTS + 1), 100)

import pytest

from ssts_engine.errors import SstsError
from ssts_engine.frames import default_calibration_frames, parse_frame_selection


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

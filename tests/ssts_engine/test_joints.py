"""The joint log: parsing, interpolation to frame times, coverage, and every error."""

from __future__ import annotations

import csv
import io as pyio
import json
import math
import re
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from ssts_engine import joints
from ssts_engine.errors import JointLogError
from ssts_engine.joints import (
    MAX_LINE_CHARS,
    compact_ranges,
    joints_at_frames,
    parse_joint_log,
    require_coverage,
)
from ssts_engine.surgery import Surgery, parse_surgery

EYE = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]


def _arm(name: str, columns: tuple[str, str, str], angle: str, length: str) -> dict[str, object]:
    rotation, insertion, bending = columns
    return {
        "name": name,
        "base_pose": EYE,
        "diameter_mm": 3.0,
        "bending_length_mm": 16.0,
        "tip_length_mm": 5.0,
        "joints": {"rotation": rotation, "insertion": insertion, "bending": bending},
        "units": {"angle": angle, "length": length},
    }


def make_surgery(*arms: dict[str, object]) -> Surgery:
    return parse_surgery(
        json.dumps(
            {
                "name": "t",
                "camera": {"width": 64, "height": 48, "fx": 50, "fy": 50, "cx": 32, "cy": 24},
                "robot": {"arms": list(arms)},
                "hand_eye_guess": EYE,
            }
        )
    )


# Left in degrees and millimetres, right in radians and metres.
TWO_ARMS = make_surgery(
    _arm("left", ("l.rot", "l.ins", "l.bend"), "deg", "mm"),
    _arm("right", ("r.rot", "r.ins", "r.bend"), "rad", "m"),
)
ONE_ARM = make_surgery(_arm("left", ("left.rot", "left.ins", "left.bending"), "deg", "mm"))

# Irregular times (a log at its own rate and offset) and values that are not linear in time.
LOG = """time_s,l.rot,l.ins,l.bend,r.rot,r.ins,r.bend
0.35,10,2,-30,0.1,0.020,0.5
0.55,20,4,-10,0.3,0.030,0.7
0.80,0,10,50,0.2,0.010,0.1
"""


def test_interpolates_linearly_between_rows_and_converts_units() -> None:
    log = parse_joint_log(LOG, TWO_ARMS)
    fj = joints_at_frames(log, TWO_ARMS, np.array([0.45, 0.70]), [3, 7])
    deg = math.pi / 180.0
    # t = 0.45: halfway between rows 1 and 2.
    left, right = fj.for_frame(3)
    assert left.rotation == pytest.approx(15 * deg)
    assert left.insertion == pytest.approx(3.0)
    assert left.bending == pytest.approx(-20 * deg)
    assert right.rotation == pytest.approx(0.2)
    assert right.insertion == pytest.approx(25.0)  # 0.025 m
    assert right.bending == pytest.approx(0.6)
    # t = 0.70: 0.6 of the way from row 2 (0.55) to row 3 (0.80).
    left, right = fj.for_frame(7)
    assert left.rotation == pytest.approx(8 * deg)  # 20 + 0.6 * (0 - 20)
    assert left.insertion == pytest.approx(7.6)  # 4 + 0.6 * 6
    assert left.bending == pytest.approx(26 * deg)  # -10 + 0.6 * 60
    assert right.rotation == pytest.approx(0.24)
    assert right.insertion == pytest.approx(18.0)  # 0.030 + 0.6 * -0.020 m
    assert right.bending == pytest.approx(0.34)
    assert fj.covered.tolist() == [True, True]
    assert fj.uncovered == []
    require_coverage(fj)


def test_rows_at_frame_times_and_at_the_ends_give_their_own_values() -> None:
    log = parse_joint_log(LOG, TWO_ARMS)
    fj = joints_at_frames(log, TWO_ARMS, np.array([0.35, 0.55, 0.80]), [0, 1, 2])
    assert [fj.for_frame(i)[0].insertion for i in range(3)] == pytest.approx([2.0, 4.0, 10.0])


def test_video_timestamps_at_29_97_fps_against_a_100_hz_log_with_an_offset() -> None:
    t_log = 0.0123 + np.arange(1200) / 100.0
    rows = [f"{t:.6f},{3 * t + 1:.9f},{-2 * t:.9f},{0.5 * t:.9f}" for t in t_log]
    text = "time_s,left.rot,left.ins,left.bending\n" + "\n".join(rows)
    log = parse_joint_log(text, ONE_ARM)
    frames = np.arange(1, 300)
    times = frames / 29.97
    fj = joints_at_frames(log, ONE_ARM, times, frames)
    rotation = np.array([fj.for_frame(int(i))[0].rotation for i in frames])
    insertion = np.array([fj.for_frame(int(i))[0].insertion for i in frames])
    # Linear in time, so linear interpolation is exact: the closed form is the reference.
    np.testing.assert_allclose(rotation, np.radians(3 * times + 1), atol=1e-9)
    np.testing.assert_allclose(insertion, -2 * times, atol=1e-8)


def test_frame_clock_interpolates_on_frame_indices() -> None:
    text = "frame,left.rot,left.ins,left.bending\n0,0,0,0\n10,10,20,-10\n20,30,20,10\n"
    log = parse_joint_log(text, ONE_ARM)
    assert log.clock == "frame"
    # The frame clock ignores the timestamps (given as nonsense here).
    fj = joints_at_frames(log, ONE_ARM, np.full(3, -99.0), [5, 10, 15])
    assert [fj.for_frame(i)[0].insertion for i in (5, 10, 15)] == pytest.approx([10, 20, 20])
    assert fj.for_frame(15)[0].rotation == pytest.approx(math.radians(20))
    assert fj.for_frame(15)[0].bending == pytest.approx(0.0)


def test_frame_clock_log_of_one_row_covers_that_frame() -> None:
    log = parse_joint_log("frame,left.rot,left.ins,left.bending\n4,1,2,3\n", ONE_ARM)
    fj = joints_at_frames(log, ONE_ARM, np.zeros(2), [4, 5])
    assert fj.for_frame(4)[0].insertion == 2.0
    assert fj.uncovered == [5]


def test_the_documented_log_parses_with_the_documented_surgery() -> None:
    docs = (Path(__file__).resolve().parents[2] / "docs" / "surgery-format.md").read_text()
    surgery = parse_surgery(re.findall(r"```json\n(.*?)```", docs, re.DOTALL)[0])
    log = parse_joint_log(re.findall(r"```csv\n(.*?)```", docs, re.DOTALL)[0], surgery)
    assert log.values.shape == (5, 6)  # the text column "gripper" is ignored
    left, right = joints_at_frames(log, surgery, np.array([0.1]), [3]).for_frame(3)
    # t = 0.1 is 0.4 of the way from the row at 0.0 to the row at 0.25.
    assert left.insertion == pytest.approx(12.4 + 0.4 * 0.7)
    assert left.rotation == pytest.approx(math.radians(10.5 + 0.4 * 0.5))
    assert right.insertion == pytest.approx(15.4)  # 0.015 + 0.4 * 0.001 m
    assert right.bending == pytest.approx(0.332)


def test_extra_columns_are_ignored_in_any_order() -> None:
    text = (
        "note,l.bend,time_s,r.bend,l.rot,spare,r.ins,r.rot,l.ins\n"
        "start,-30,0.35,0.5,10,1,0.020,0.1,2\n"
        "mid,-10,0.55,0.7,20,,0.030,0.3,4\n"
    )
    log = parse_joint_log(text, TWO_ARMS)
    assert log.columns == ("l.rot", "l.ins", "l.bend", "r.rot", "r.ins", "r.bend")
    np.testing.assert_allclose(log.values[1], [20, 4, -10, 0.3, 0.030, 0.7])
    np.testing.assert_allclose(log.keys, [0.35, 0.55])


def test_bom_crlf_spaces_quotes_and_blank_lines_are_accepted() -> None:
    text = '\ufeff "time_s" , left.rot ,"left.ins",left.bending\r\n\r\n 0.0 , 1 , 2 , 3 \r\n1.0,"2",3,4\r\n\r\n'
    for data in (text, text.encode("utf-8"), text.removeprefix("\ufeff").encode("utf-8-sig")):
        log = parse_joint_log(data, ONE_ARM)
        np.testing.assert_allclose(log.keys, [0.0, 1.0])
        np.testing.assert_allclose(log.values, [[1, 2, 3], [2, 3, 4]])
        assert log.lines.tolist() == [3, 4]


def test_surgery_joint_names_with_spaces_match_stripped_headers() -> None:
    surgery = make_surgery(_arm("left", (" a ", "b", "c "), "deg", "mm"))
    log = parse_joint_log("time_s,a,b,c\n0,1,2,3\n1,1,2,3\n", surgery)
    fj = joints_at_frames(log, surgery, np.array([0.5]), [0])
    assert fj.for_frame(0)[0].insertion == 2.0


def test_log_arrays_are_read_only_with_the_documented_shapes() -> None:
    log = parse_joint_log(LOG, TWO_ARMS)
    assert log.keys.shape == (3,)
    assert log.values.shape == (3, 6)
    assert len(log) == 3
    with pytest.raises(ValueError, match="read-only"):
        log.values[0, 0] = 1.0


def test_parsing_is_deterministic_and_independent_of_the_path_taken() -> None:
    # A quote in the body sends the parser down the csv path instead of numpy's.
    quoted = LOG.replace("0.55,20", '"0.55",20')
    a, b = parse_joint_log(LOG, TWO_ARMS), parse_joint_log(quoted, TWO_ARMS)
    np.testing.assert_array_equal(a.values, b.values)
    np.testing.assert_array_equal(a.keys, b.keys)


def test_a_100k_row_log_parses_quickly() -> None:
    t = np.arange(100_000) / 1000.0
    rows = "\n".join(f"{x:.3f},{x:.4f},{2 * x:.4f},{-x:.4f},7" for x in t)
    text = "time_s,left.rot,left.ins,left.bending,other\n" + rows
    started = time.perf_counter()
    log = parse_joint_log(text, ONE_ARM)
    elapsed = time.perf_counter() - started
    assert log.values.shape == (100_000, 3)
    assert log.values[-1, 1] == pytest.approx(2 * 99.999)
    assert elapsed < 2.0, f"{elapsed:.2f} s for 100k rows (about 0.1 s expected)"


HEADER = "time_s,left.rot,left.ins,left.bending\n"

ERRORS = [
    ("empty", "", ["joint log is empty", "left.rot, left.ins, left.bending"]),
    ("blank", "\n  \n", ["joint log is empty"]),
    ("header only", HEADER, ["header but no data rows"]),
    (
        "missing column",
        "time_s,left.rot,left.ins\n0,1,2\n",
        ["joint log column 'left.bending' missing; found: time_s, left.rot, left.ins"],
    ),
    (
        "two missing",
        "time_s,left.rot,x\n0,1,2\n",
        ["columns 'left.ins', 'left.bending' missing; found: time_s, left.rot, x"],
    ),
    ("no clock", "t,left.rot,left.ins,left.bending\n0,1,2,3\n", ["'time_s'", "'frame'", "found: t,"]),
    ("two clocks", "time_s,frame,left.rot,left.ins,left.bending\n0,0,1,2,3\n", ["both"]),
    ("duplicate column", "time_s,left.rot,left.rot,left.ins,left.bending\n0,1,1,2,3\n", ["'left.rot' appears 2 times"]),
    ("one time row", HEADER + "0,1,2,3\n", ["at least 2 rows"]),
    ("repeated time", HEADER + "0,1,2,3\n0.1,1,2,3\n0.1,1,2,3\n", ["strictly increasing", "row 3 (line 4)"]),
    ("time goes back", HEADER + "0,1,2,3\n0.2,1,2,3\n0.1,1,2,3\n", ["row 3 (line 4)", "0.1 after 0.2"]),
    ("nan value", HEADER + "0,1,2,3\n1,1,nan,3\n", ["row 2 (line 3), column 'left.ins'", "nan", "finite"]),
    ("inf value", HEADER + "0,1,2,3\n1,1,2,-inf\n", ["row 2 (line 3), column 'left.bending'", "finite"]),
    ("nan time", HEADER + "0,1,2,3\nNaN,1,2,3\n", ["row 2 (line 3), column 'time_s'", "finite"]),
    ("text value", HEADER + "0,abc,2,3\n1,1,2,3\n", ["row 1 (line 2), column 'left.rot'", "'abc'", "not a number"]),
    ("empty cell", HEADER + "0,1,2,3\n1,1,,3\n", ["row 2 (line 3), column 'left.ins'", "is empty"]),
    ("short row", HEADER + "0,1,2,3\n1,1,2\n", ["row 2 (line 3) has 3 fields, the header has 4"]),
    ("long row", HEADER + "0,1,2,3,4\n", ["row 1 (line 2) has 5 fields"]),
    ("fractional frame", "frame,left.rot,left.ins,left.bending\n0,1,2,3\n2.5,1,2,3\n", ["0-based frame index", "2.5"]),
    ("negative frame", "frame,left.rot,left.ins,left.bending\n-1,1,2,3\n", ["0-based frame index"]),
    ("frames go back", "frame,left.rot,left.ins,left.bending\n3,1,2,3\n2,1,2,3\n", ["'frame' must be strictly"]),
]


@pytest.mark.parametrize(("text", "fragments"), [e[1:] for e in ERRORS], ids=[e[0] for e in ERRORS])
def test_bad_logs_say_what_and_where(text: str, fragments: list[str]) -> None:
    with pytest.raises(JointLogError) as info:
        parse_joint_log(text, ONE_ARM)
    for fragment in fragments:
        assert fragment in str(info.value)


@pytest.mark.parametrize("quoted", [False, True], ids=["numpy path", "csv path"])
def test_value_errors_are_located_on_both_parsing_paths(quoted: bool) -> None:
    extra = ',"x"' if quoted else ",x"
    text = "time_s,left.rot,left.ins,left.bending,note\n" + f"0,1,2,3{extra}\n1,1,inf,3{extra}\n"
    with pytest.raises(JointLogError, match=r"row 2 \(line 3\), column 'left.ins'.*finite"):
        parse_joint_log(text, ONE_ARM)


def test_non_utf8_bytes_are_refused() -> None:
    with pytest.raises(JointLogError, match="UTF-8"):
        parse_joint_log(HEADER.encode() + b"0,1,2,\xff\n", ONE_ARM)


def test_uncovered_frames_are_reported_not_extrapolated() -> None:
    text = HEADER + "1.0,0,10,0\n2.0,0,20,0\n"
    log = parse_joint_log(text, ONE_ARM)
    frames = np.arange(90)
    fj = joints_at_frames(log, ONE_ARM, frames / 30.0, frames)
    assert fj.uncovered == [*range(30), *range(61, 90)]
    assert fj.covered[30:61].all()
    assert math.isnan(fj.joints[10][0].insertion)
    assert fj.for_frame(45)[0].insertion == pytest.approx(15.0)
    with pytest.raises(JointLogError, match=r"does not cover frame 10 \(time 0.333 s\)"):
        fj.for_frame(10)
    with pytest.raises(KeyError):
        fj.for_frame(500)
    with pytest.raises(JointLogError) as info:
        require_coverage(fj)
    message = str(info.value)
    assert "59 of 90 requested frames: 0-29, 61-89" in message
    assert "the log spans time_s 1.000-2.000 s" in message
    assert "the requested frames span time_s 0.000-2.967 s" in message


def test_frames_just_beyond_the_ends_are_covered_within_the_tolerance() -> None:
    log = parse_joint_log(HEADER + "1.0,0,10,0\n2.0,0,20,0\n", ONE_ARM)
    fj = joints_at_frames(log, ONE_ARM, np.array([0.9995, 2.0005, 2.002]), [0, 1, 2])
    assert fj.covered.tolist() == [True, True, False]
    assert fj.for_frame(1)[0].insertion == 20.0  # the end value, not an extrapolation
    strict = joints_at_frames(log, ONE_ARM, np.array([0.9995]), [0], tolerance_s=0.0)
    assert strict.uncovered == [0]


def test_frame_clock_coverage_is_reported_in_frames() -> None:
    log = parse_joint_log("frame,left.rot,left.ins,left.bending\n5,0,0,0\n20,0,0,0\n", ONE_ARM)
    fj = joints_at_frames(log, ONE_ARM, np.zeros(4), [3, 4, 5, 21])
    with pytest.raises(JointLogError) as info:
        require_coverage(fj)
    assert "3 of 4 requested frames: 3-4, 21" in str(info.value)
    assert "the log spans frames 5-20, the requested frames span frames 3-21" in str(info.value)


def test_mismatched_frame_times_and_indices_are_refused() -> None:
    log = parse_joint_log(LOG, TWO_ARMS)
    with pytest.raises(ValueError, match=r"\(3,\) and \(2,\)"):
        joints_at_frames(log, TWO_ARMS, np.zeros(3), [0, 1])
    with pytest.raises(ValueError, match="0-based"):
        joints_at_frames(log, TWO_ARMS, np.zeros(1), [-1])


def test_a_log_parsed_for_another_surgery_is_refused() -> None:
    log = parse_joint_log(HEADER + "0,1,2,3\n1,1,2,3\n", ONE_ARM)
    with pytest.raises(JointLogError, match=r"lacks column 'l\.rot'"):
        joints_at_frames(log, TWO_ARMS, np.zeros(1), [0])


def test_compact_ranges() -> None:
    assert compact_ranges([0, 1, 2, 3, 297, 298, 299]) == "0-3, 297-299"
    assert compact_ranges([7, 5, 9, 5, 6]) == "5-7, 9"
    assert compact_ranges([]) == ""
    assert compact_ranges(range(0, 40, 2), limit=3) == "0, 2, 4, and 17 more ranges"


@pytest.mark.parametrize(
    ("where", "text", "line"),
    [
        ("ignored column", HEADER.replace("\n", ",note\n") + "0,1,2,3,a\n1,1,2,3," + "x" * 5_000_000 + "\n", 3),
        ("quoted value", HEADER + '0,1,2,3\n1,1,"' + "2" * 5_000_000 + '",3\n', 3),
        ("header", HEADER.replace("\n", ",") + "n" * 5_000_000 + "\n0,1,2,3,4\n", 1),
        ("number", HEADER + "0,1,2,3\n1," + "1" * 5_000_000 + ",2,3\n", 3),
        ("one line without end", HEADER + "0," * 3_000_000, 2),
    ],
    ids=lambda v: v if isinstance(v, str) and len(v) < 30 else "",
)
def test_a_field_of_megabytes_is_a_joint_log_error_naming_its_line(where: str, text: str, line: int) -> None:
    """The csv module would raise its own error past 128 KiB: the line's length is refused first."""
    for data in (text, text.encode()):
        with pytest.raises(JointLogError, match=f"joint log line {line} has more than {MAX_LINE_CHARS} characters"):
            parse_joint_log(data, ONE_ARM)


def numeric_log(rows: int, *, note: bool) -> str:
    """A 100 Hz log with six-decimal values; `note` adds a text column that numpy cannot read."""
    t = np.arange(rows) / 100.0
    table = np.column_stack([t, np.sin(t) * 30, 20 + np.cos(t) * 5, np.sin(2 * t) * 40])
    body = pyio.StringIO()
    np.savetxt(body, table, fmt="%.6f", delimiter=",", newline=",ok\n" if note else "\n")
    return HEADER.replace("\n", ",note\n" if note else "\n") + body.getvalue()


@pytest.mark.parametrize("note", [False, True], ids=["numbers only", "with a text column"])
def test_memory_while_parsing_follows_the_typed_columns_not_the_text(note: bool) -> None:
    """Parsing holds a block of text and the typed columns (twice, while they are joined), never every
    row as Python strings: at 10 MB that was 6.7x the columns (numbers only) and 24x (with text)."""
    data = numeric_log(120_000, note=note).encode()
    tracemalloc.start()
    try:
        log = parse_joint_log(data, ONE_ARM)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    result = log.keys.nbytes + log.values.nbytes + log.lines.nbytes
    assert len(log) == 120_000 and len(data) > 4_000_000
    assert peak < 2 * result + 8 * 1024 * 1024, f"peak {peak / 1e6:.1f} MB for {result / 1e6:.1f} MB of columns"


def reference_rows(text: str) -> tuple[list[int], list[list[float]]]:
    """The independent reader: Python's csv module over the whole text, line by line."""
    lines, rows = [], []
    for n, line in enumerate(text.removeprefix("\ufeff").splitlines(), start=1):
        if line.strip() and n > 1:
            fields = next(csv.reader([line], skipinitialspace=True))
            lines.append(n)
            rows.append([float(fields[c]) for c in (0, 1, 2, 3)])
    return lines, rows


@pytest.mark.parametrize("block", [7, 64, 1000])
@pytest.mark.parametrize("ending", ["\n", "\r\n", "\r"], ids=["LF", "CRLF", "CR"])
def test_blocks_of_any_size_give_the_rows_of_the_whole_text(
    monkeypatch: pytest.MonkeyPatch, block: int, ending: str
) -> None:
    rows = [f"{i / 10},{i}.5,{2 * i},-{i}" for i in range(300)]
    rows[40] = ' "4.0" ,"40.5",80,-40'  # a quote sends this block down the csv path
    rows[100:100] = ["", "   "]  # blank lines count as lines
    text = "\ufeff" + HEADER.rstrip("\n") + ending + ending.join(rows) + ending
    monkeypatch.setattr(joints, "_BLOCK_BYTES", block)
    lines, values = reference_rows(text)
    for data in (text, text.encode(), pyio.BytesIO(text.encode())):
        log = parse_joint_log(data, ONE_ARM)
        assert log.lines.tolist() == lines
        np.testing.assert_array_equal(np.column_stack([log.keys, log.values]), values)


def test_errors_in_later_blocks_name_the_row_line_and_byte(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(joints, "_BLOCK_BYTES", 16)
    rows = [f"{i},1,2,3" for i in range(50)]
    rows[40] = "40,1,x,3"
    rows[10:10] = [""]  # row 41 is on line 43: the header, and a blank line before it
    with pytest.raises(JointLogError, match=r"row 41 \(line 43\), column 'left.ins': value 'x' is not a number"):
        parse_joint_log(HEADER + "\n".join(rows), ONE_ARM)
    data = (HEADER + "\n".join(rows[:30])).encode() + b"\n30,1,\xff,3\n"
    at = data.index(b"\xff")
    with pytest.raises(JointLogError, match=rf"not UTF-8 text \(byte {at}\)"):
        parse_joint_log(data, ONE_ARM)


def test_a_log_file_parses_as_its_bytes(tmp_path: Path) -> None:
    text = numeric_log(5000, note=True)
    (tmp_path / "joints.csv").write_text(text)
    with (tmp_path / "joints.csv").open("rb") as f:
        from_file = parse_joint_log(f, ONE_ARM)
    from_bytes = parse_joint_log(text.encode(), ONE_ARM)
    np.testing.assert_array_equal(from_file.values, from_bytes.values)
    np.testing.assert_array_equal(from_file.lines, from_bytes.lines)

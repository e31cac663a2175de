"""The joint log: a CSV of joint values, and their values at the video's frames.

The log has a header naming a clock column, `time_s` (seconds on the video's clock) or
`frame` (0-based frame index), and the joint columns of the surgery description; other
columns are ignored. Values stay in the arms' own units until `joints_at_frames`, which
interpolates them linearly to the frames and converts them to radians and millimetres.
Frames outside the log are reported, never extrapolated (docs/surgery-format.md).
"""

from __future__ import annotations

import codecs
import csv
import io
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import IO, Literal

import numpy as np
from numpy.typing import NDArray

from .errors import JointLogError
from .kinematics import ArmJoints, joints_from_raw
from .surgery import Surgery

Clock = Literal["time_s", "frame"]

_CLOCKS: tuple[Clock, Clock] = ("time_s", "frame")
# A line holds one row of numbers; a longer one is no joint log (and csv refuses a field of 128 KiB).
MAX_LINE_CHARS = 64 * 1024
# Read and parsed at a time: bounds the text and the per-row objects held while parsing.
_BLOCK_BYTES = 1024 * 1024
_SHOWN_CELL_CHARS = 40


@dataclass(frozen=True, eq=False)
class JointLog:
    """A parsed joint log, in the log's own units.

    Attributes:
        clock: the clock column, `time_s` or `frame`.
        keys: (n,) strictly increasing clock values (seconds, or frame indices).
        columns: the surgery's joint columns, in `Surgery.joint_columns()` order.
        values: (n, len(columns)) joint values as written in the log.
        lines: (n,) the 1-based line of the file each row came from, for messages.
    """

    clock: Clock
    keys: NDArray[np.float64]
    columns: tuple[str, ...]
    values: NDArray[np.float64]
    lines: NDArray[np.int64] = field(repr=False)

    def __len__(self) -> int:
        return int(self.keys.shape[0])


@dataclass(frozen=True, eq=False)
class FrameJoints:
    """Joint values at requested frames.

    Attributes:
        frame_indices: (m,) the requested frame indices.
        joints: per requested frame, per arm (surgery order), in radians and mm. An
            uncovered frame holds NaN joints: read them through `for_frame`.
        covered: (m,) whether the log spans each frame.
        clock: the log's clock.
        log_range: first and last clock value of the log.
        query: (m,) the clock value of each requested frame (seconds or frame index).
    """

    frame_indices: NDArray[np.int64]
    joints: tuple[tuple[ArmJoints, ...], ...]
    covered: NDArray[np.bool_]
    clock: Clock
    log_range: tuple[float, float]
    query: NDArray[np.float64]
    _position: dict[int, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # Frame index -> first position in the request: for_frame is called once per frame.
        position: dict[int, int] = {}
        for k, i in enumerate(self.frame_indices.tolist()):
            position.setdefault(i, k)
        object.__setattr__(self, "_position", position)

    def for_frame(self, i: int) -> tuple[ArmJoints, ...]:
        """The joints of frame `i` (a frame index), per arm.

        Raises:
            JointLogError: the log does not cover frame `i`.
            KeyError: frame `i` was not requested.
        """
        k = self._position.get(i)
        if k is None:
            raise KeyError(f"frame {i} was not among the requested frames")
        if not self.covered[k]:
            raise JointLogError(
                f"the joint log does not cover frame {i} "
                f"({_span(self.clock, float(self.query[k]))}); "
                f"the log spans {_span(self.clock, *self.log_range)}"
            )
        return self.joints[k]

    @property
    def uncovered(self) -> list[int]:
        """Requested frame indices that the log does not cover, in request order."""
        return [int(i) for i in self.frame_indices[~self.covered]]


def parse_joint_log(source: str | bytes | IO[bytes], surgery: Surgery) -> JointLog:
    """Parse a joint log CSV for `surgery`.

    Accepts UTF-8 with or without a BOM, LF or CRLF line ends, spaces around names and
    values, blank lines, and columns the surgery does not name (ignored). The log is read
    in blocks of lines, so parsing holds a block of text and the typed columns, never the
    whole text split into rows.

    Args:
        source: the CSV as text, bytes, or a binary file object read to its end.
        surgery: names the joint columns to read.

    Raises:
        JointLogError: naming the row (and line of the file) and column at fault; a line of
            more than `MAX_LINE_CHARS` characters.
    """
    if isinstance(source, str):
        source = source.encode("utf-8", "surrogatepass")  # a lone surrogate is then refused as not UTF-8
    table: _Table | None = None
    line = 0
    for text in _text_blocks(io.BytesIO(source) if isinstance(source, bytes) else source):
        lines = text.removeprefix("\ufeff").splitlines() if line == 0 else text.splitlines()
        _check_line_lengths(lines, line)
        kept = [k for k, row in enumerate(lines) if row.strip()]
        if table is None and kept:
            table = _Table(_header(lines[kept[0]], surgery), surgery)
            kept = kept[1:]
        if table is not None and kept:
            table.add([lines[k] for k in kept], line + 1 + np.array(kept, dtype=np.int64), quoted='"' in text)
        line += len(lines)
    if table is None:
        raise JointLogError(
            "joint log is empty: expected a header line (time_s or frame, then the joint "
            f"columns {', '.join(surgery.joint_columns())}) and data rows"
        )
    return table.finish()


def joints_at_frames(
    log: JointLog,
    surgery: Surgery,
    frame_times: NDArray[np.float64],
    frame_indices: Sequence[int] | NDArray[np.integer],
    tolerance_s: float = 1e-3,
) -> FrameJoints:
    """Interpolate the log linearly to the requested frames and convert to engine units.

    Args:
        log: the parsed joint log.
        surgery: the surgery the log was parsed for.
        frame_times: (m,) the timestamps in seconds of the requested frames, from the video
            container (`VideoInfo.timestamps[frame_indices]`); unused by a `frame` log.
        frame_indices: (m,) the requested frames (0-based).
        tolerance_s: a time_s log still covers a frame this close beyond one of its ends
            (rounding in the written times); the frame takes the end value.

    Raises:
        JointLogError: the log lacks a column of this surgery.
        ValueError: `frame_times` and `frame_indices` do not match.
    """
    times = np.array(frame_times, dtype=np.float64)
    indices = np.array(frame_indices, dtype=np.int64)
    if indices.ndim != 1 or times.shape != indices.shape:
        raise ValueError(
            f"frame_times and frame_indices must both have shape (m,), got {times.shape} and {indices.shape}"
        )
    if indices.size and indices.min() < 0:
        raise ValueError(f"frame indices are 0-based, got {int(indices.min())}")
    absent = [c for c in surgery.joint_columns() if c not in log.columns]
    if absent:
        raise JointLogError(f"joint log lacks column '{absent[0]}' of this surgery")

    lo, hi = float(log.keys[0]), float(log.keys[-1])
    if log.clock == "frame":
        query = indices.astype(np.float64)
        covered = (query >= lo) & (query <= hi)
    else:
        query = times
        covered = (query >= lo - tolerance_s) & (query <= hi + tolerance_s)
    # np.interp clamps at the ends: exactly what the tolerance allows, and uncovered frames
    # are overwritten with NaN below.
    raw = {name: np.interp(query, log.keys, log.values[:, j]) for j, name in enumerate(log.columns)}
    for column in raw.values():
        column[~covered] = np.nan

    per_arm = [
        [
            joints_from_raw(arm, r, ins, b)
            for r, ins, b in zip(
                raw[arm.joints.rotation].tolist(),
                raw[arm.joints.insertion].tolist(),
                raw[arm.joints.bending].tolist(),
                strict=True,
            )
        ]
        for arm in surgery.arms
    ]
    joints = tuple(tuple(arm_joints[k] for arm_joints in per_arm) for k in range(indices.size))
    for array in (indices, covered, query):
        array.setflags(write=False)
    return FrameJoints(
        frame_indices=indices,
        joints=joints,
        covered=covered,
        clock=log.clock,
        log_range=(lo, hi),
        query=query,
    )


def require_coverage(fj: FrameJoints) -> None:
    """Raise unless the log covers every requested frame.

    Raises:
        JointLogError: listing the uncovered frames as ranges (e.g. "0-3, 297-299") and the
            log's span against the requested frames' span.
    """
    uncovered = fj.uncovered
    if not uncovered:
        return
    q = fj.query
    raise JointLogError(
        f"the joint log does not cover {len(uncovered)} of {fj.frame_indices.size} requested "
        f"frames: {compact_ranges(uncovered)}; the log spans {_span(fj.clock, *fj.log_range)}, "
        f"the requested frames span {_span(fj.clock, float(q.min()), float(q.max()))}"
    )


def compact_ranges(indices: Sequence[int], limit: int = 8) -> str:
    """Frame indices as ranges: [0, 1, 2, 3, 297, 298, 299] -> "0-3, 297-299".

    At most `limit` ranges are written, then how many more there are.
    """
    values = sorted(set(indices))
    ranges: list[tuple[int, int]] = []
    for v in values:
        if ranges and v == ranges[-1][1] + 1:
            ranges[-1] = (ranges[-1][0], v)
        else:
            ranges.append((v, v))
    parts = [str(a) if a == b else f"{a}-{b}" for a, b in ranges[:limit]]
    if len(ranges) > limit:
        parts.append(f"and {len(ranges) - limit} more ranges")
    return ", ".join(parts)


def _span(clock: Clock, lo: float, hi: float | None = None) -> str:
    if clock == "time_s":
        return f"time {lo:.3f} s" if hi is None else f"time_s {lo:.3f}-{hi:.3f} s"
    return f"frame {int(lo)}" if hi is None else f"frames {int(lo)}-{int(hi)}"


def _clock_column(header: list[str]) -> Clock:
    present = [c for c in _CLOCKS if c in header]
    if len(present) == 2:
        raise JointLogError("joint log has both a 'time_s' and a 'frame' column; keep exactly one clock")
    if not present:
        raise JointLogError(
            "joint log needs a clock column, 'time_s' (seconds on the video's clock) or "
            f"'frame' (0-based frame index); found: {', '.join(header)}"
        )
    return present[0]


def _text_blocks(stream: IO[bytes]) -> Iterator[str]:
    """The stream's text in blocks of whole lines, about `_BLOCK_BYTES` each, without a leading BOM.

    A block ends after a line end (LF; CR in a file without LF), so a CRLF pair and a
    character of several bytes stay whole. A line too long to end within a block is
    passed on as it is, for `_check_line_lengths` to refuse.
    """
    pending, offset = b"", 0  # bytes read but not yet passed on; their place in the stream
    while chunk := stream.read(_BLOCK_BYTES):
        data = pending + chunk
        if offset == 0 and data.startswith(codecs.BOM_UTF8):
            data, offset = data[len(codecs.BOM_UTF8) :], len(codecs.BOM_UTF8)
        cut = data.rfind(b"\n") + 1 or data.rfind(b"\r", 0, len(data) - 1) + 1
        if not cut and len(data) > 4 * MAX_LINE_CHARS:  # a UTF-8 character has at most 4 bytes
            cut = len(data)
        if cut:
            yield _decode(data[:cut], offset)
        pending, offset = data[cut:], offset + cut
    if pending:
        yield _decode(pending, offset)


def _decode(data: bytes, offset: int) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise JointLogError(f"joint log is not UTF-8 text (byte {offset + exc.start}); save the CSV as UTF-8") from None


def _check_line_lengths(lines: list[str], before: int) -> None:
    if max(map(len, lines), default=0) > MAX_LINE_CHARS:
        k = next(k for k, row in enumerate(lines) if len(row) > MAX_LINE_CHARS)
        raise JointLogError(
            f"joint log line {before + k + 1} has more than {MAX_LINE_CHARS} characters: a line holds "
            "one row of numbers separated by commas"
        )


def _header(line: str, surgery: Surgery) -> list[str]:
    """The header's names, checked: one clock, each joint column of the surgery exactly once."""
    try:
        header = [name.strip() for name in next(csv.reader([line], skipinitialspace=True))]
    except csv.Error as exc:
        raise JointLogError(f"joint log header line cannot be read as CSV ({exc})") from None
    clock = _clock_column(header)
    # Header names are stripped, so the surgery's names are matched stripped too.
    wanted = [c.strip() for c in surgery.joint_columns()]
    missing = [c for c in wanted if c not in header]
    if missing:
        listed = ", ".join(f"'{c}'" for c in missing)
        plural = "s" if len(missing) > 1 else ""
        raise JointLogError(f"joint log column{plural} {listed} missing; found: {', '.join(header)}")
    for name in [clock, *wanted]:
        if header.count(name) > 1:
            raise JointLogError(f"joint log column '{name}' appears {header.count(name)} times")
    return header


class _Table:
    """The clock and joint columns of the data rows, parsed a block of rows at a time."""

    def __init__(self, header: list[str], surgery: Surgery) -> None:
        self.header = header
        self.surgery = surgery
        self.clock = _clock_column(header)
        self.names = [self.clock, *(c.strip() for c in surgery.joint_columns())]
        self.columns = [header.index(c) for c in self.names]
        self.keys: list[NDArray[np.float64]] = []
        self.values: list[NDArray[np.float64]] = []
        self.lines: list[NDArray[np.int64]] = []
        self.rows = 0

    def add(self, rows: list[str], lines: NDArray[np.int64], *, quoted: bool) -> None:
        """Parse data rows (`lines`: the line of each); `quoted`: some hold a quote."""
        where = _Where(self.names, lines, self.rows)
        numbers = None if quoted else _read_plain(rows, len(self.header), self.columns)
        if numbers is None:
            numbers = _read_csv(rows, len(self.header), self.columns, where)
        _check_finite(numbers, where)
        self.keys.append(numbers[:, 0].copy())
        self.values.append(np.ascontiguousarray(numbers[:, 1:]))
        self.lines.append(lines)
        self.rows += len(rows)

    def finish(self) -> JointLog:
        if not self.rows:
            raise JointLogError("joint log has a header but no data rows")
        keys, values, lines = np.concatenate(self.keys), np.concatenate(self.values), np.concatenate(self.lines)
        self.keys, self.values, self.lines = [], [], []
        _check_clock(self.clock, keys, lines)
        for array in (keys, values, lines):
            array.setflags(write=False)
        columns = tuple(self.surgery.joint_columns())
        return JointLog(clock=self.clock, keys=keys, columns=columns, values=values, lines=lines)


@dataclass(frozen=True)
class _Where:
    """Names a cell in messages: the columns read, the rows' lines, the rows before these."""

    names: list[str]
    lines: NDArray[np.int64]
    first_row: int

    def row(self, r: int) -> str:
        return f"joint log row {self.first_row + r + 1} (line {self.lines[r]})"


def _check_clock(clock: Clock, keys: NDArray[np.float64], lines: NDArray[np.int64]) -> None:
    if clock == "frame":
        fractional = np.flatnonzero((keys != np.round(keys)) | (keys < 0))
        if fractional.size:
            r = int(fractional[0])
            raise JointLogError(
                f"joint log row {r + 1} (line {lines[r]}), column 'frame': "
                f"expected a 0-based frame index, got {float(keys[r])}"
            )
    elif keys.shape[0] < 2:
        raise JointLogError("joint log has a single row: a time_s log needs at least 2 rows to interpolate")
    back = np.flatnonzero(np.diff(keys) <= 0)
    if back.size:
        r = int(back[0]) + 1
        raise JointLogError(
            f"joint log column '{clock}' must be strictly increasing: row {r + 1} "
            f"(line {lines[r]}) has {float(keys[r])} after {float(keys[r - 1])}"
        )


def _read_plain(rows: list[str], width: int, columns: list[int]) -> NDArray[np.float64] | None:
    """Rows without quotes by numpy's C parser (~8x faster than csv + float()), or None.

    Any problem (ragged rows, a cell that is not a number) is left to `_read_csv`, which names it.
    """
    if any(row.count(",") != width - 1 for row in rows):
        return None
    try:
        return np.loadtxt(rows, delimiter=",", comments=None, ndmin=2, dtype=np.float64, usecols=columns)
    except ValueError:
        return None


def _read_csv(rows: list[str], width: int, columns: list[int], where: _Where) -> NDArray[np.float64]:
    try:
        fields = [next(csv.reader([row], skipinitialspace=True)) for row in rows]
    except csv.Error as exc:
        raise JointLogError(f"joint log rows from line {where.lines[0]} cannot be read as CSV ({exc})") from None
    for r, row_fields in enumerate(fields):
        if len(row_fields) != width:
            raise JointLogError(f"{where.row(r)} has {len(row_fields)} fields, the header has {width}")
    cells = np.array([[row_fields[c] for c in columns] for row_fields in fields], dtype=str)
    return _to_float(cells, where)


def _check_finite(numbers: NDArray[np.float64], where: _Where) -> None:
    bad = ~np.isfinite(numbers)
    if bad.any():
        r, j = (int(x) for x in np.argwhere(bad)[0])
        raise JointLogError(
            f"{where.row(r)}, column '{where.names[j]}': value {float(numbers[r, j])} is not a finite number"
        )


def _to_float(cells: NDArray[np.str_], where: _Where) -> NDArray[np.float64]:
    """Cells to numbers; a non-numeric cell is named by row and column."""
    try:
        return cells.astype(np.float64)
    except ValueError:
        r, j = _first_unparsable(cells)
        what = "is empty" if not cells[r, j].strip() else "is not a number"
        raise JointLogError(
            f"{where.row(r)}, column '{where.names[j]}': value {_shown(cells[r, j].strip())} {what}"
        ) from None


def _shown(cell: str) -> str:
    return repr(cell if len(cell) <= _SHOWN_CELL_CHARS else cell[: _SHOWN_CELL_CHARS - 3] + "...")


def _first_unparsable(cells: NDArray[np.str_]) -> tuple[int, int]:
    for r, row in enumerate(cells):
        for j, cell in enumerate(row):
            try:
                float(cell)
            except ValueError:
                return r, j
    raise AssertionError("numpy refused a table that float() accepts")

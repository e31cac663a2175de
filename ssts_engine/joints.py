"""The joint log: a CSV of joint values, and their values at the video's frames.

The log has a header naming a clock column, `time_s` (seconds on the video's clock) or
`frame` (0-based frame index), and the joint columns of the surgery description; other
columns are ignored. Values stay in the arms' own units until `joints_at_frames`, which
interpolates them linearly to the frames and converts them to radians and millimetres.
Frames outside the log are reported, never extrapolated (docs/surgery-format.md).
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .errors import JointLogError
from .kinematics import ArmJoints, joints_from_raw
from .surgery import Surgery

Clock = Literal["time_s", "frame"]

_CLOCKS: tuple[Clock, Clock] = ("time_s", "frame")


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


def parse_joint_log(text: str | bytes, surgery: Surgery) -> JointLog:
    """Parse a joint log CSV for `surgery`.

    Accepts UTF-8 with or without a BOM, LF or CRLF line ends, spaces around names and
    values, blank lines, and columns the surgery does not name (ignored).

    Raises:
        JointLogError: naming the row (and line of the file) and column at fault.
    """
    if isinstance(text, bytes):
        try:
            text = text.decode("utf-8-sig")
        except UnicodeDecodeError as exc:
            raise JointLogError(f"joint log is not UTF-8 text (byte {exc.start}); save the CSV as UTF-8") from exc
    text = text.removeprefix("\ufeff")
    numbered = [(n, line) for n, line in enumerate(text.splitlines(), start=1) if line.strip()]
    if not numbered:
        raise JointLogError(
            "joint log is empty: expected a header line (time_s or frame, then the joint "
            f"columns {', '.join(surgery.joint_columns())}) and data rows"
        )
    header = [name.strip() for name in next(csv.reader([numbered[0][1]], skipinitialspace=True))]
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

    body = numbered[1:]
    if not body:
        raise JointLogError("joint log has a header but no data rows")
    lines = np.array([n for n, _ in body], dtype=np.int64)
    names = [clock, *wanted]
    numbers = _read_table([line for _, line in body], header, names, lines)

    keys = np.ascontiguousarray(numbers[:, 0])
    values = np.ascontiguousarray(numbers[:, 1:])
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
    for array in (keys, values, lines):
        array.setflags(write=False)
    return JointLog(clock=clock, keys=keys, columns=tuple(surgery.joint_columns()), values=values, lines=lines)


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


def _read_table(body: list[str], header: list[str], names: list[str], lines: NDArray[np.int64]) -> NDArray[np.float64]:
    """The named columns of the data rows as numbers (n, len(names))."""
    columns = [header.index(c) for c in names]
    if not any('"' in line for line in body):
        # numpy's C parser is ~8x faster than csv + float(); any problem (quotes, ragged rows,
        # text in an ignored column) falls back to the exact path below, which names it.
        table: NDArray[np.float64] | None
        try:
            table = np.loadtxt(body, delimiter=",", comments=None, ndmin=2, dtype=np.float64)
        except ValueError:
            table = None
        if table is not None and table.shape[1] == len(header):
            return _check_finite(table[:, columns], names, lines)
    rows = list(csv.reader(body, skipinitialspace=True))
    widths = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    ragged = np.flatnonzero(widths != len(header))
    if ragged.size:
        r = int(ragged[0])
        raise JointLogError(
            f"joint log row {r + 1} (line {lines[r]}) has {widths[r]} fields, the header has {len(header)}"
        )
    return _to_float(np.array(rows, dtype=str)[:, columns], names, lines)


def _check_finite(numbers: NDArray[np.float64], names: list[str], lines: NDArray[np.int64]) -> NDArray[np.float64]:
    bad = ~np.isfinite(numbers)
    if bad.any():
        r, j = (int(x) for x in np.argwhere(bad)[0])
        raise JointLogError(
            f"joint log row {r + 1} (line {lines[r]}), column '{names[j]}': "
            f"value {float(numbers[r, j])} is not a finite number"
        )
    return numbers


def _to_float(cells: NDArray[np.str_], names: list[str], lines: NDArray[np.int64]) -> NDArray[np.float64]:
    """Cells to numbers; a non-numeric or non-finite cell is named by row and column."""
    try:
        numbers = cells.astype(np.float64)
    except ValueError:
        r, j = _first_unparsable(cells)
        what = "is empty" if not cells[r, j].strip() else "is not a number"
        raise JointLogError(
            f"joint log row {r + 1} (line {lines[r]}), column '{names[j]}': value {cells[r, j].strip()!r} {what}"
        ) from None
    return _check_finite(numbers, names, lines)


def _first_unparsable(cells: NDArray[np.str_]) -> tuple[int, int]:
    for r, row in enumerate(cells):
        for j, cell in enumerate(row):
            try:
                float(cell)
            except ValueError:
                return r, j
    raise AssertionError("numpy refused a table that float() accepts")

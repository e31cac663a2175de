"""Which frames to use: user selections ("0,7,14", "0-299") and the default calibration set.

A selection is parsed into ranges and every bound is checked against the frame count before
anything is built, so its cost follows the length of the text, never the size of its ranges.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from .errors import SstsError

# The largest frame count a selection may name when the video is not known yet (its bounds
# are checked again against the video); a frame index has at most 10 digits.
MAX_FRAME_COUNT = 2**31
# Indices and ranges in one selection, and indices in a list of frames.
MAX_SELECTION_PARTS = 100_000
MAX_SELECTION_CHARS = 25 * MAX_SELECTION_PARTS
_MAX_DIGITS = len(str(MAX_FRAME_COUNT))
_SHOWN_CHARS = 60
# ASCII digits only: str.isdigit() and int() also take other scripts' digits, and differently.
_PART = re.compile(r"([0-9]+)\s*(?:-\s*([0-9]+))?")


def parse_frame_ranges(text: str, frame_count: int | None) -> list[range]:
    """Parse a comma-separated list of 0-based indices and inclusive `a-b` ranges.

    Args:
        text: e.g. "0,7,14", "3-5, 9".
        frame_count: the video's frames; None: not known yet (indices below `MAX_FRAME_COUNT`).

    Returns:
        The selected frames as sorted, disjoint, non-adjacent ranges.

    Raises:
        SstsError: a part that is not an index or a range, a backward range, more than
            `MAX_SELECTION_PARTS` parts, frames outside the video, or no frame at all.
    """
    shown = _shown(text)
    if len(text) > MAX_SELECTION_CHARS or text.count(",") >= MAX_SELECTION_PARTS:
        raise SstsError(
            f"frame selection {shown} has more than {MAX_SELECTION_PARTS} parts or {MAX_SELECTION_CHARS} "
            "characters: select frames with a-b ranges (e.g. '0-299')"
        )
    limit = MAX_FRAME_COUNT if frame_count is None else frame_count
    ranges: list[range] = []
    outside: list[str] = []
    for raw in text.split(","):
        part = raw.strip()
        if not part:
            continue
        first, last = _bounds(part, shown)
        if last >= limit:
            outside.append(part)
        else:
            ranges.append(range(first, last + 1))
    if outside:
        listed = ", ".join(_shown(p) for p in outside[:5]) + (", ..." if len(outside) > 5 else "")
        where = (
            f"outside the video's 0-{frame_count - 1}"
            if frame_count is not None
            else f"past the largest frame index, {MAX_FRAME_COUNT - 1}"
        )
        raise SstsError(f"frame selection {shown}: {listed} {_are(len(outside))} {where}")
    if not ranges:
        raise SstsError(f"frame selection {shown} selects no frame")
    return _merged(ranges)


def parse_frame_selection(text: str, frame_count: int) -> list[int]:
    """The sorted distinct 0-based frames a selection names (`parse_frame_ranges`), each below `frame_count`."""
    return [i for r in parse_frame_ranges(text, frame_count) for i in r]


def check_frame_indices(indices: Sequence[int], frame_count: int) -> list[int]:
    """A list of 0-based frames, sorted and without repeats, each checked against `frame_count`.

    Raises:
        SstsError: no index, more than `MAX_SELECTION_PARTS`, or an index outside the video.
    """
    if not indices:
        raise SstsError("the frame list selects no frame")
    if len(indices) > MAX_SELECTION_PARTS:
        raise SstsError(
            f"the frame list has {len(indices)} indices, more than {MAX_SELECTION_PARTS}: "
            "select frames with a-b ranges (e.g. '0-299')"
        )
    outside = sorted({i for i in indices if not 0 <= i < frame_count})
    if outside:
        listed = ", ".join(str(i) for i in outside[:5]) + (", ..." if len(outside) > 5 else "")
        raise SstsError(f"frames {listed} {_are(len(outside))} outside the video's 0-{frame_count - 1}")
    return sorted(set(indices))


def default_calibration_frames(frame_count: int, count: int = 19, fraction: float = 0.2) -> list[int]:
    """`count` frames spread evenly over the first `fraction` of the video."""
    if frame_count <= 0:
        raise SstsError("the video has no frames")
    last = max(0, int(np.floor(frame_count * fraction)) - 1)
    picks = np.linspace(0, last, num=min(count, last + 1)).round().astype(int)
    return sorted(set(int(i) for i in picks))


def _bounds(part: str, shown: str) -> tuple[int, int]:
    match = _PART.fullmatch(part)
    if match is None:
        raise SstsError(
            f"frame selection {shown}: {_shown(part)} is not an index or an a-b range "
            "(expected e.g. '0,7,14' or '0-299', with the digits 0-9)"
        )
    low, high = match.groups(match.group(1))
    first, last = _index(low), _index(high)
    if last < first:
        raise SstsError(f"frame range {_shown(part)} runs backwards: write it as {_shown(f'{high}-{low}')}")
    return first, last


def _index(digits: str) -> int:
    digits = digits.lstrip("0") or "0"
    # Past every frame count (int() would even refuse more than 4300 digits).
    return int(digits) if len(digits) <= _MAX_DIGITS else MAX_FRAME_COUNT * 10


def _merged(ranges: list[range]) -> list[range]:
    ranges.sort(key=lambda r: r.start)
    merged = [ranges[0]]
    for r in ranges[1:]:
        if r.start <= merged[-1].stop:
            merged[-1] = range(merged[-1].start, max(merged[-1].stop, r.stop))
        else:
            merged.append(r)
    return merged


def _are(count: int) -> str:
    return "is" if count == 1 else "are"


def _shown(text: str) -> str:
    return repr(text if len(text) <= _SHOWN_CHARS else text[: _SHOWN_CHARS - 3] + "...")

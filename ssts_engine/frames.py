"""Which frames to use: user selections ("0,7,14", "0-299") and the default calibration set."""

from __future__ import annotations

import numpy as np

from .errors import SstsError


def parse_frame_selection(text: str, frame_count: int) -> list[int]:
    """Parse a comma-separated list of 0-based indices and inclusive `a-b` ranges."""
    indices: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        bounds = part.split("-", 1)
        if not all(v.strip().isdigit() for v in bounds):
            raise SstsError(
                f"frame selection '{text}': '{part}' is not an index or an a-b range "
                "(expected e.g. '0,7,14' or '0-299')"
            )
        a, b = int(bounds[0]), int(bounds[-1])
        if b < a:
            raise SstsError(f"frame range '{part}' runs backwards: write it as {b}-{a}")
        indices.extend(range(a, b + 1))
    if not indices:
        raise SstsError(f"frame selection '{text}' selects no frame")
    bad = sorted({i for i in indices if not 0 <= i < frame_count})
    if bad:
        raise SstsError(
            f"frame selection '{text}': frames {bad[:5]}{'...' if len(bad) > 5 else ''} are outside "
            f"the video's 0-{frame_count - 1}"
        )
    return sorted(set(indices))


def default_calibration_frames(frame_count: int, count: int = 19, fraction: float = 0.2) -> list[int]:
    """`count` frames spread evenly over the first `fraction` of the video."""
    if frame_count <= 0:
        raise SstsError("the video has no frames")
    last = max(0, int(np.floor(frame_count * fraction)) - 1)
    picks = np.linspace(0, last, num=min(count, last + 1)).round().astype(int)
    return sorted(set(int(i) for i in picks))

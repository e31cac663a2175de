"""Frames of a stored video, decoded, and the image encodings of the exports.

Frame `n` (0-based) is the n-th frame in presentation order, as `ssts_engine.io` numbers them;
its timestamp is the one stored at upload. One frame: the decoder seeks to the keyframe at or
before that timestamp and decodes forward to the frame whose timestamp matches, so one frame
costs at most a GOP of decoding, not the whole video. Should the container not seek (or the
frame not be found after the seek), the engine's streaming reader is the fallback. Many frames
(`iter_frames`): one pass of the engine's streaming reader, unless they lie so far apart that
seeking to each costs less.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path

import av
import numpy as np
from numpy.typing import NDArray

from ssts_engine import VideoError, io

# Frames decoded by one seek (up to a GOP; encoders default to 12-250): where the frames asked
# for lie further apart on average, seeking to each decodes fewer frames than one pass.
SEEK_COST_FRAMES = 60


def read_frame(path: Path, index: int, timestamps: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Frame `index` of the video at `path` as RGB uint8 (H, W, 3); `timestamps` are the stored ones."""
    frame = _seek_frame(path, index, timestamps)
    if frame is None:
        frame = io.read_frames(path, [index])[index]
    return frame


def iter_frames(
    path: Path, indices: Sequence[int], timestamps: NDArray[np.float64]
) -> Iterator[tuple[int, NDArray[np.uint8]]]:
    """(index, RGB uint8 (H, W, 3)) for each of `indices`, in ascending order, one frame in
    memory at a time.

    Raises:
        VideoError: the video has fewer frames than asked for, or does not decode.
    """
    wanted = sorted(set(indices))
    if not wanted:
        return
    if wanted[-1] + 1 > len(wanted) * SEEK_COST_FRAMES:
        for index in wanted:
            yield index, read_frame(path, index, timestamps)
        return
    pending = set(wanted)
    for index, frame in io.iter_frames(path, wanted[0], wanted[-1] + 1):
        if index in pending:
            pending.discard(index)
            yield index, np.asarray(frame, dtype=np.uint8)
    if pending:
        raise VideoError(f"{path}: frames {sorted(pending)[:10]} not found: the video has fewer frames")


def _seek_frame(path: Path, index: int, timestamps: NDArray[np.float64]) -> NDArray[np.uint8] | None:
    target = float(timestamps[index])
    # Half the gap to the nearest neighbour: the tolerance within which a decoded frame is this one.
    gaps = np.diff(timestamps[max(index - 1, 0) : index + 2])
    tolerance = float(gaps.min()) / 2 if gaps.size else 1.0
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            time_base = stream.time_base
            if time_base is None:
                return None
            start = stream.start_time if stream.start_time is not None else 0
            container.seek(start + int(target / float(time_base)), stream=stream, backward=True, any_frame=False)
            for frame in container.decode(stream):
                if frame.pts is None:
                    return None
                t = (frame.pts - start) * float(time_base)
                if abs(t - target) < tolerance:
                    image: NDArray[np.uint8] = np.asarray(frame.to_ndarray(format="rgb24"), dtype=np.uint8)
                    return image
                if t > target + tolerance:
                    return None  # the seek landed after the frame: let the streaming reader find it
    except (av.error.FFmpegError, OSError, IndexError):
        return None
    return None



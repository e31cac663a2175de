"""One frame of a stored video, decoded by seeking to the keyframe before it.

Frame `n` (0-based) is the n-th frame in presentation order, as `ssts_engine.io` numbers them;
its timestamp is the one stored at upload. The decoder seeks to the keyframe at or before that
timestamp and decodes forward to the frame whose timestamp matches, so one frame costs at most
a GOP of decoding, not the whole video. Should the container not seek (or the frame not be found
after the seek), the engine's streaming reader is the fallback.
"""

from __future__ import annotations

from pathlib import Path

import av
import cv2
import numpy as np
from numpy.typing import NDArray

from ssts_engine import io

JPEG_QUALITY = 90


def read_frame(path: Path, index: int, timestamps: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Frame `index` of the video at `path` as RGB uint8 (H, W, 3); `timestamps` are the stored ones."""
    frame = _seek_frame(path, index, timestamps)
    if frame is None:
        frame = io.read_frames(path, [index])[index]
    return frame


def encode_jpeg(rgb: NDArray[np.uint8]) -> bytes:
    ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError("JPEG encoding of a frame failed")
    return bytes(jpg.tobytes())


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



"""Video through PyAV: frame indices are 0-based in presentation order, and timestamps come
from the container (pts * time_base relative to the stream's start), never from an assumed
frame rate."""

from __future__ import annotations

import math
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Literal

import av
import av.error
import numpy as np
from numpy.typing import NDArray

from ..errors import VideoError
from ..joints import compact_ranges
from ._files import Image, PathLike

# Demuxers that read a still image: FFmpeg opens a PNG or JPEG as a one-frame "video".
_IMAGE_FORMATS = ("image2", "_pipe")


@dataclass(frozen=True, eq=False)
class VideoInfo:
    """What `probe_video` found.

    Attributes:
        width, height: frame size in pixels.
        frame_count: decoded frames.
        fps: the container's average rate, for display only: use `timestamps`.
        timestamps: (frame_count,) seconds of each frame, in presentation order, from the
            container's pts relative to the stream's start time.
    """

    width: int
    height: int
    frame_count: int
    fps: float
    timestamps: NDArray[np.float64]


VideoCheck = Literal["decode", "keyframes"]


def probe_video(path: PathLike, check: VideoCheck = "decode") -> VideoInfo:
    """Read the whole video stream once to count its frames and collect their timestamps.

    `check="decode"` decodes every frame: `frame_count` is then the number of frames that
    `read_frames` and `iter_frames` deliver, and any undecodable frame is found.
    `check="keyframes"` reads every packet (its timestamp and size) but decodes only key
    frames: the first, the last, and one at least every `KEYFRAME_CHECK_SPACING_BYTES` of
    stream between. Ten to a hundred times faster, it finds what is not a video, a wrong
    frame size, truncation and broken streams, but not damage between the key frames it
    decodes, which then surfaces when the frames are read (`VideoError` from `iter_frames`).

    Raises:
        VideoError: missing file, not a video, no video stream, no frame, no timestamps,
            truncated or corrupt stream.
    """
    pts: list[int] | None = None
    if check == "keyframes":
        with _open(path) as container:
            pts = _packet_pts(path, container)
    with _open(path) as container:
        stream = container.streams.video[0]
        if pts is None:
            pts = _decoded_pts(path, container)
        if not pts:
            raise VideoError(f"{path}: the video stream has no frames")
        time_base = stream.time_base
        if time_base is None:
            raise VideoError(f"{path}: the video stream has no time base")
        start = stream.start_time if stream.start_time is not None else min(pts)
        timestamps = (np.array(pts, dtype=np.float64) - start) * float(time_base)
        back = np.flatnonzero(np.diff(timestamps) <= 0)
        if back.size:
            i = int(back[0]) + 1
            raise VideoError(
                f"{path}: frame timestamps are not increasing at frame {i} "
                f"({timestamps[i]:.6f} s after {timestamps[i - 1]:.6f} s); remux the video"
            )
        _check_complete(path, container, stream, timestamps, float(start * time_base))
        rate = stream.average_rate
        fps = float(rate) if rate else _median_rate(timestamps)
        timestamps.setflags(write=False)
        return VideoInfo(
            width=stream.codec_context.width,
            height=stream.codec_context.height,
            frame_count=len(pts),
            fps=fps,
            timestamps=timestamps,
        )


def read_frames(path: PathLike, indices: Sequence[int]) -> dict[int, Image]:
    """The requested frames as RGB uint8 (H, W, 3), keyed by frame index.

    Streams through the video once and converts only the requested frames.

    Raises:
        VideoError: as `probe_video`, or an index outside the video.
    """
    wanted = {int(i) for i in indices}
    if not wanted:
        return {}
    if min(wanted) < 0:
        raise VideoError(f"frame indices are 0-based, got {min(wanted)}")
    last = max(wanted)
    found: dict[int, Image] = {}
    count = 0
    with _open(path) as container:
        for i, frame in _decode(path, container):
            count = i + 1
            if i in wanted:
                found[i] = frame.to_ndarray(format="rgb24")
            if i >= last:
                break
    missing = sorted(wanted - found.keys())
    if missing:
        raise VideoError(
            f"{path}: frames {compact_ranges(missing)} requested but the video has {count} frames (0-{count - 1})"
        )
    return found


def iter_frames(path: PathLike, start: int = 0, stop: int | None = None) -> Iterator[tuple[int, Image]]:
    """Stream (index, RGB uint8 (H, W, 3)) for frames start <= index < stop, in order.

    Raises:
        VideoError: as `probe_video`.
    """
    if start < 0 or (stop is not None and stop < start):
        raise ValueError(f"expected 0 <= start <= stop, got start={start}, stop={stop}")
    with _open(path) as container:
        for i, frame in _decode(path, container):
            if stop is not None and i >= stop:
                return
            if i >= start:
                yield i, frame.to_ndarray(format="rgb24")


def write_video(path: PathLike, frames: Iterable[Image], fps: float | Fraction, *, crf: int = 18) -> None:
    """Write RGB uint8 (H, W, 3) frames as H.264 (yuv420p) at a constant `fps`.

    Frame i gets pts i / fps exactly (29.97 is kept as 2997/100). An MP4 gets its index at
    the front (faststart). The file appears only when complete: it is written beside `path`
    and renamed.

    Raises:
        VideoError: no frames, frames of a bad or changing shape, odd width or height
            (yuv420p halves the chroma), or a bad fps.
    """
    # MP4 index first: players can start before the end arrives, and a cut file is caught.
    options = {"movflags": "faststart"} if Path(path).suffix.lower() in (".mp4", ".mov") else {}
    _write_frames(
        path,
        frames,
        fps,
        codec="libx264",
        pix_fmt="yuv420p",
        codec_options={"crf": str(crf)},
        container_options=options,
        check=_check_h264_frame,
    )


def write_lossless_video(path: PathLike, frames: Iterable[Image], fps: float | Fraction) -> None:
    """Write RGB uint8 (H, W, 3) frames as FFV1 in Matroska: it decodes to exactly these pixels.

    FFV1 stores bgr0, the same 8-bit RGB samples repacked, so `read_frames` gives back the
    input bit for bit (any width and height). Frame i gets pts i / fps, which Matroska keeps
    to the millisecond (exact at 25 fps). The output is deterministic (bitexact: no encoder
    version, no random track ids) and appears only when complete.

    Raises:
        VideoError: no frames, frames of a bad or changing shape, or a bad fps.
    """
    _write_frames(
        path,
        frames,
        fps,
        codec="ffv1",
        pix_fmt="bgr0",
        # Level 3 with per-slice CRCs (the archival profile); every frame is a key frame.
        codec_options={"level": "3", "slicecrc": "1", "g": "1"},
        container_options={"fflags": "+bitexact"},
        container_format="matroska",
        check=_check_rgb_frame,
    )


def _write_frames(
    path: PathLike,
    frames: Iterable[Image],
    fps: float | Fraction,
    *,
    codec: str,
    pix_fmt: str,
    codec_options: dict[str, str],
    container_options: dict[str, str],
    check: Callable[[NDArray[Any], PathLike], None],
    container_format: str | None = None,
) -> None:
    """Encode frames at a constant rate to a file beside `path`, renamed onto it when complete."""
    if not (isinstance(fps, Fraction) or math.isfinite(fps)) or fps <= 0:
        raise VideoError(f"fps must be a positive number, got {fps}")
    rate = Fraction(fps).limit_denominator(100_000)
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.stem}.", suffix=target.suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        container = av.open(str(tmp), mode="w", format=container_format, options=container_options)
    except (av.error.FFmpegError, ValueError) as exc:
        tmp.unlink(missing_ok=True)
        raise VideoError(f"{path}: cannot write a video there ({exc})") from exc
    closed = False
    try:
        stream: Any = None
        shape: tuple[int, ...] = ()
        for i, image in enumerate(frames):
            image = np.asarray(image)
            if stream is None:
                shape = image.shape
                check(image, path)
                stream = container.add_stream(codec, rate=rate)
                stream.width, stream.height = shape[1], shape[0]
                stream.pix_fmt = pix_fmt
                stream.codec_context.time_base = 1 / rate
                stream.options = codec_options
            elif image.shape != shape or image.dtype != np.uint8:
                raise VideoError(f"{path}: frame {i} is {image.dtype} {image.shape}, frame 0 was uint8 {shape}")
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts = i
            frame.time_base = 1 / rate
            container.mux(stream.encode(frame))
        if stream is None:
            raise VideoError(f"{path}: no frames to write")
        container.mux(stream.encode(None))
        container.close()
        closed = True
        os.replace(tmp, target)
    except BaseException:
        if not closed:
            container.close()
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def _open(path: PathLike) -> Iterator[Any]:
    """A video container opened for reading, its first video stream checked."""
    if not Path(path).is_file():
        raise VideoError(f"{path}: no such file")
    try:
        container = av.open(str(path), mode="r")
    except av.error.FFmpegError as exc:
        raise VideoError(
            f"{path}: cannot open as a video ({exc.strerror}); expected a video file such as "
            "MP4 or MKV (an MP4 cut short loses its index and cannot be opened)"
        ) from exc
    try:
        fmt = container.format.name
        if not container.streams.video:
            raise VideoError(f"{path}: the file ({fmt}) has no video stream (audio only, or cut short?)")
        if any(fmt == f or fmt.endswith(f) for f in _IMAGE_FORMATS):
            raise VideoError(f"{path}: a still image ({fmt}), not a video")
        # Frame and slice threads: decoding is the cost of every read.
        container.streams.video[0].thread_type = "AUTO"
        yield container
    finally:
        container.close()


def _decoded_pts(path: PathLike, container: Any) -> list[int]:
    """The pts of every decoded frame, in presentation order."""
    pts: list[int] = []
    for i, frame in _decode(path, container):
        if frame.pts is None:
            raise VideoError(
                f"{path}: frame {i} has no presentation timestamp (a raw elementary "
                "stream?); remux it into MP4 or MKV, e.g. ffmpeg -i in.h264 -c copy out.mp4"
            )
        pts.append(frame.pts)
    return pts


# The keyframes check decodes the first and the last key frame, and one at least every this
# many bytes of stream between (a 1 GB recording: about 64 of its ~260 key frames).
KEYFRAME_CHECK_SPACING_BYTES = 16 << 20


def _packet_pts(path: PathLike, container: Any) -> list[int] | None:
    """The pts of every frame from its packet, decoding key frames spread over the stream;
    sorted into presentation order. None when packets carry no pts (raw streams): decode
    them instead."""
    stream = container.streams.video[0]
    stream.codec_context.skip_frame = "NONKEY"
    size = (stream.codec_context.width, stream.codec_context.height)
    pts: list[int] = []
    decoded = 0
    since_decoded = KEYFRAME_CHECK_SPACING_BYTES  # the first key frame is decoded
    last_key: Any = None  # the latest key frame not decoded, decoded at the end

    def decode(packet: Any) -> int:
        frames = 0
        for frame in stream.decode(packet):
            if (frame.width, frame.height) != size:
                raise VideoError(f"{path}: frame size changes within the stream; re-encode it at one size")
            frames += 1
        return frames

    try:
        for packet in container.demux(stream):
            if not packet.size or packet.is_discard:  # the final flush, an edit-list lead-in
                continue
            if packet.pts is None:
                return None
            if packet.is_corrupt:  # a packet cut short gives no frame, as in decoding
                continue
            pts.append(packet.pts)
            since_decoded += packet.size
            if packet.is_keyframe:
                if since_decoded >= KEYFRAME_CHECK_SPACING_BYTES:
                    decoded += decode(packet)
                    since_decoded, last_key = 0, None
                else:
                    last_key = packet
        if last_key is not None:
            decoded += decode(last_key)
        decoded += decode(None)  # frames the decoder's threads still hold
    except av.error.FFmpegError as exc:
        raise VideoError(
            f"{path}: reading failed after {len(pts)} frames ({exc.strerror}): the file is truncated or corrupt"
        ) from exc
    if pts and decoded == 0:
        raise VideoError(f"{path}: no key frame of the stream decodes: the file is corrupt")
    return sorted(pts)


def _decode(path: PathLike, container: Any) -> Iterator[tuple[int, Any]]:
    """Decoded frames of the first video stream, numbered in presentation order."""
    stream = container.streams.video[0]
    i = 0
    try:
        for frame in container.decode(stream):
            yield i, frame
            i += 1
    except av.error.FFmpegError as exc:
        raise VideoError(
            f"{path}: decoding failed after {i} frames ({exc.strerror}): the file is truncated or corrupt"
        ) from exc


def _check_complete(
    path: PathLike, container: Any, stream: Any, timestamps: NDArray[np.float64], start_s: float
) -> None:
    """Compare the decoded frames with what the container declares, to catch truncation.

    Containers disagree on whether a declared duration counts from 0 or from the stream's
    start: the decoded end is taken from 0, the lenient reading.
    """
    count = timestamps.shape[0]
    # A couple of frames may be dropped legitimately (edit lists, leading B-frames).
    if stream.frames and count < stream.frames - 2:
        raise VideoError(
            f"{path}: decoded {count} frames but the container declares {stream.frames}: "
            "the file is truncated or corrupt"
        )
    declared: float | None = None
    if stream.duration is not None and stream.time_base is not None:
        declared = float(stream.duration * stream.time_base)
    elif container.duration is not None and len(container.streams) == 1:
        declared = container.duration / av.time_base
    if declared is None:
        return
    interval = 1.0 / _median_rate(timestamps) if count > 1 else 0.0
    if count == 1 and stream.average_rate:
        interval = 1.0 / float(stream.average_rate)
    decoded = start_s + float(timestamps[-1]) + interval
    if decoded < declared - 2.0 * interval - 0.01 * declared:
        raise VideoError(
            f"{path}: decoded {decoded:.3f} s of video but the container declares "
            f"{declared:.3f} s: the file is truncated or corrupt"
        )


def _median_rate(timestamps: NDArray[np.float64]) -> float:
    if timestamps.shape[0] < 2:
        return 0.0
    return float(1.0 / np.median(np.diff(timestamps)))


def _check_rgb_frame(image: NDArray[Any], path: PathLike) -> None:
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise VideoError(f"{path}: frames must be RGB uint8 of shape (H, W, 3), got {image.dtype} {image.shape}")


def _check_h264_frame(image: NDArray[Any], path: PathLike) -> None:
    _check_rgb_frame(image, path)
    h, w = image.shape[:2]
    if h % 2 or w % 2:
        raise VideoError(
            f"{path}: H.264 yuv420p needs an even width and height, got {w}x{h}; crop or pad the frames by one pixel"
        )

"""The engine's file access: video, frame archives, masks, JSON and the text inputs.

Everything else in the engine takes arrays, text, bytes or open files
(`frame_archive` reads an archive from a file object). Video goes through PyAV: frame
indices are 0-based in presentation order, and timestamps come from the container
(pts * time_base relative to the stream's start), never from an assumed frame rate.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO, Literal

import av
import av.error
import cv2
import numpy as np
from numpy.typing import NDArray

from .errors import (
    CheckpointError,
    FrameArchiveError,
    JointLogError,
    PretrainedWeightsError,
    SstsError,
    SurgeryFormatError,
    VideoError,
)
from .frame_archive import SNIFF_BYTES, ArchiveFormat, FrameArchive, FrameArchiveInfo, FrameArchiveLimits, sniff_archive
from .joints import JointLog, compact_ranges, parse_joint_log
from .surgery import Surgery, parse_surgery

if TYPE_CHECKING:
    from .segmentation.checkpoint import Checkpoint

PathLike = str | os.PathLike[str]
Image = NDArray[np.uint8]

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


def frame_archive_format(path: PathLike) -> ArchiveFormat | None:
    """The file's archive format by its content, not its name: "zip", "tar", "tar.gz", or None."""
    with _open_binary(path) as f:
        return sniff_archive(f.read(SNIFF_BYTES), os.fstat(f.fileno()).st_size)


def convert_frame_archive(
    archive: PathLike,
    video: PathLike,
    fps: float | Fraction,
    *,
    frame_size: tuple[int, int] | None = None,
    limits: FrameArchiveLimits = FrameArchiveLimits(),
) -> FrameArchiveInfo:
    """Make a zip or tar of numbered PNG/JPEG frames a lossless video (`write_lossless_video`).

    The archive is read member by member, never extracted (`ssts_engine.frame_archive`);
    frames are decoded one at a time. Frame i of the video is the i-th image in order of
    the number in its name, at i / fps seconds. A gzipped tar is unpacked to an anonymous
    temporary file beside `video`.

    Args:
        frame_size: (width, height) every frame must have, checked on each image's header
            before anything is decoded; None: the first frame's.

    Raises:
        FrameArchiveError: not an archive, or the archive or a member is at fault (`member`).
        FrameSizeMismatch: a frame is not `frame_size`.
        FrameArchiveTooLarge: the archive unpacks past `limits`.
        VideoError: a bad fps.
    """
    if not (isinstance(fps, Fraction) or math.isfinite(fps)) or fps <= 0:
        raise VideoError(f"fps must be a positive number, got {fps}")
    target = Path(video)
    target.parent.mkdir(parents=True, exist_ok=True)
    with _open_binary(archive) as f, ExitStack() as stack:
        fmt = sniff_archive(f.read(SNIFF_BYTES), os.fstat(f.fileno()).st_size)
        f.seek(0)
        if fmt is None:
            raise FrameArchiveError(f"{archive}: not a zip or tar archive")
        scratch = stack.enter_context(tempfile.TemporaryFile(dir=target.parent)) if fmt == "tar.gz" else None
        try:
            frames = stack.enter_context(FrameArchive(f, fmt, frame_size=frame_size, limits=limits, scratch=scratch))
            write_lossless_video(target, frames.frames(), fps)
        except FrameArchiveError as exc:
            exc.args = (f"{archive}: {exc}",)
            raise
        return frames.info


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


def read_text(path: PathLike) -> str:
    """A UTF-8 text file (a BOM is dropped).

    Raises:
        SstsError: the file cannot be read or is not UTF-8; the message names the file.
    """
    return _read_text(path, SstsError)


def load_surgery(path: PathLike) -> Surgery:
    """Read and parse a surgery description; errors name the file and the field."""
    text = _read_text(path, lambda msg: SurgeryFormatError("$", msg))
    try:
        return parse_surgery(text)
    except SurgeryFormatError as exc:
        raise SurgeryFormatError(exc.field, f"{exc.message} (in {path})") from exc


def load_joint_log(path: PathLike, surgery: Surgery) -> JointLog:
    """Read and parse a joint log CSV for `surgery`, a block at a time; errors name the file."""
    try:
        with Path(path).open("rb") as f:
            return parse_joint_log(f, surgery)
    except OSError as exc:
        raise JointLogError(f"{path}: cannot read: {exc.strerror}") from exc
    except JointLogError as exc:
        raise JointLogError(f"{path}: {exc}") from exc


def write_mask_png(path: PathLike, mask: NDArray[Any]) -> None:
    """Write a (H, W) mask (bool, 0/1 or 0/255) as a 0/255 single-channel PNG, atomically.

    Raises:
        ValueError: the mask is not 2-D or holds other values.
    """
    m = np.asarray(mask)
    if m.ndim != 2:
        raise ValueError(f"a mask must have shape (H, W), got {m.shape}")
    values = np.unique(m)
    if m.dtype == np.bool_ or set(values.tolist()) <= {0, 1}:
        out = (m != 0).astype(np.uint8) * 255
    elif set(values.tolist()) <= {0, 255}:
        out = m.astype(np.uint8)
    else:
        raise ValueError(
            f"a mask must hold 0/1 or 0/255 values, got {values[:6].tolist()}" + ("..." if values.size > 6 else "")
        )
    ok, png = cv2.imencode(".png", out)
    if not ok:
        raise SstsError(f"{path}: PNG encoding failed")
    _write_atomic(path, png.tobytes())


def read_mask_png(path: PathLike) -> Image:
    """A mask PNG as (H, W) uint8 0/1: non-zero is foreground in a 0/1 mask, >= 128 in 0/255.

    A colour PNG counts its alpha channel if it has one (as Label Studio does), otherwise its
    brightest channel.

    Raises:
        SstsError: the file is missing or not an image; the message names the file.
    """
    data = _read_bytes(path, SstsError)
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise SstsError(f"{path}: not a readable image")
    if image.ndim == 3:
        image = image[..., 3] if image.shape[2] == 4 else image.max(axis=2)
    top = int(image.max()) if image.size else 0
    threshold = 1 if top <= 1 else (int(np.iinfo(image.dtype).max) + 1) // 2
    return (image >= threshold).astype(np.uint8)


def read_mask_folder(path: PathLike) -> dict[int, Image]:
    """The masks of a labels folder (`NNNNN.png`, named by 0-based frame index) as 0/1 uint8, by index.

    Raises:
        SstsError: the folder is missing, holds no mask, or a PNG whose name is not a frame index.
    """
    folder = Path(path)
    if not folder.is_dir():
        raise SstsError(f"{folder}: no such folder; give the labels folder that `ssts calibrate` wrote (OUT/labels)")
    masks: dict[int, Image] = {}
    for file in sorted(folder.glob("*.png")):
        if not file.stem.isdigit():
            raise SstsError(f"{file}: mask files are named by their 0-based frame index, e.g. 00042.png")
        masks[int(file.stem)] = read_mask_png(file)
    if not masks:
        raise SstsError(f"{folder}: holds no NNNNN.png mask")
    return masks


def write_image(path: PathLike, image_rgb: Image) -> None:
    """Write an RGB uint8 (H, W, 3) picture as PNG or JPEG (by the suffix), atomically."""
    suffix = Path(path).suffix.lower()
    if suffix not in (".png", ".jpg", ".jpeg"):
        raise ValueError(f"{path}: pictures are written as .png or .jpg, not {suffix or 'no suffix'}")
    ok, data = cv2.imencode(suffix, cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise SstsError(f"{path}: {suffix} encoding failed")
    _write_atomic(path, data.tobytes())


def write_text(path: PathLike, text: str) -> None:
    """Write UTF-8 text atomically."""
    _write_atomic(path, text.encode("utf-8"))


def write_json(path: PathLike, obj: Any) -> None:
    """Write `obj` as JSON (indent 2, numpy arrays and scalars as lists and numbers), atomically.

    Raises:
        ValueError: `obj` holds NaN or infinity, which JSON cannot hold.
        TypeError: `obj` holds a type JSON cannot hold.
    """
    text = json.dumps(obj, indent=2, allow_nan=False, default=_json_default) + "\n"
    _write_atomic(path, text.encode("utf-8"))


def read_state_dict(path: PathLike) -> dict[str, Any]:
    """A torch state dict file (e.g. torchvision's resnet18 .pth) as {key: tensor} on the CPU.

    Loaded with `weights_only=True`: tensors and plain containers only, no pickled code.

    Raises:
        PretrainedWeightsError: the file is missing, not a torch file, or not a dict of tensors.
    """
    import torch  # here, not at the top: the rest of io does not need torch's import time

    if not Path(path).is_file():
        raise PretrainedWeightsError(f"{path}: no such file")
    try:
        state = torch.load(str(path), weights_only=True, map_location="cpu")
    except Exception as exc:  # torch raises pickle, zip, EOF and runtime errors alike
        raise PretrainedWeightsError(
            f"{path}: not a readable torch state dict ({type(exc).__name__}: {exc}); expected a file saved "
            "with torch.save(model.state_dict(), path), such as torchvision's resnet18 weights"
        ) from exc
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise PretrainedWeightsError(
            f"{path}: holds a {type(state).__name__}, not a state dict of tensors; save model.state_dict()"
        )
    return {str(k): v for k, v in state.items()}


def write_checkpoint(path: PathLike, data: bytes) -> None:
    """Write segmentation checkpoint bytes (`checkpoint_to_bytes`) atomically."""
    _write_atomic(path, data)


def read_checkpoint(path: PathLike) -> Checkpoint:
    """Read a segmentation checkpoint; errors name the file.

    Raises:
        CheckpointError: the file is missing, unreadable or not an SSTS checkpoint.
    """
    from .segmentation.checkpoint import checkpoint_from_bytes

    data = _read_bytes(path, CheckpointError)
    try:
        return checkpoint_from_bytes(data)
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from exc


def mask_filename(frame_index: int) -> str:
    """The file name of a frame's mask: 0-based index on 5 digits, "00042.png"."""
    if frame_index < 0:
        raise ValueError(f"frame indices are 0-based, got {frame_index}")
    return f"{frame_index:05d}.png"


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


def _open_binary(path: PathLike) -> BinaryIO:
    try:
        return Path(path).open("rb")
    except OSError as exc:
        raise VideoError(f"{path}: cannot read: {exc.strerror}") from exc


def _read_bytes(path: PathLike, error: Callable[[str], Exception]) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise error(f"{path}: cannot read: {exc.strerror}") from exc


def _read_text(path: PathLike, error: Callable[[str], Exception]) -> str:
    data = _read_bytes(path, error)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(f"{path}: not UTF-8 text (byte {exc.start})") from exc


def _write_atomic(path: PathLike, data: bytes) -> None:
    """Write to a temporary file beside `path`, then rename: readers never see half a file."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")

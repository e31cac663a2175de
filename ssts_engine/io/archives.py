"""Frame archives (zip or tar of numbered PNG/JPEG frames) made lossless videos; the archive
itself is read by `ssts_engine.frame_archive`, member by member."""

from __future__ import annotations

import math
import os
import tempfile
from contextlib import ExitStack
from fractions import Fraction
from pathlib import Path

from ..errors import FrameArchiveError, VideoError
from ..frame_archive import (
    SNIFF_BYTES,
    ArchiveFormat,
    FrameArchive,
    FrameArchiveInfo,
    FrameArchiveLimits,
    sniff_archive,
)
from ._files import PathLike, _open_binary
from .video import write_lossless_video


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

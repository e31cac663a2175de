"""The engine's file access, by what is read or written: video (`video`), frame archives
(`archives`), masks and pictures as PNG (`masks`), checkpoints (`checkpoints`), and text,
JSON and the text inputs (`_files`).

Everything else in the engine takes arrays, text, bytes or open files (`frame_archive` reads
an archive from a file object).
"""

from ._files import Image, PathLike, load_joint_log, load_surgery, read_text, write_json, write_text
from .archives import convert_frame_archive, frame_archive_format
from .checkpoints import read_checkpoint, read_state_dict, write_checkpoint
from .masks import (
    decode_mask_png,
    decode_png,
    encode_jpeg,
    encode_mask_png,
    encode_png,
    mask_filename,
    read_mask_folder,
    read_mask_png,
    write_image,
    write_mask_png,
)
from .video import (
    KEYFRAME_CHECK_SPACING_BYTES,
    VideoCheck,
    VideoInfo,
    iter_frames,
    probe_video,
    read_frames,
    write_lossless_video,
    write_video,
)

__all__ = [
    "KEYFRAME_CHECK_SPACING_BYTES",
    "Image",
    "PathLike",
    "VideoCheck",
    "VideoInfo",
    "convert_frame_archive",
    "decode_mask_png",
    "decode_png",
    "encode_jpeg",
    "encode_mask_png",
    "encode_png",
    "frame_archive_format",
    "iter_frames",
    "load_joint_log",
    "load_surgery",
    "mask_filename",
    "probe_video",
    "read_checkpoint",
    "read_frames",
    "read_mask_folder",
    "read_mask_png",
    "read_state_dict",
    "read_text",
    "write_checkpoint",
    "write_image",
    "write_json",
    "write_lossless_video",
    "write_mask_png",
    "write_text",
    "write_video",
]

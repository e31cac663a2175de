"""Masks and pictures as PNG (and JPEG): the one place they are encoded and decoded, in
memory and in files. A mask is (H, W): 0/1 in memory, 0/255 in a mask PNG; a label map
(0 background, i + 1 for arm i) is stored with its values as they are."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from ..errors import SstsError
from ._files import Image, PathLike, _read_bytes, _write_atomic

JPEG_QUALITY = 90


def encode_png(image: NDArray[np.uint8]) -> bytes:
    """A lossless PNG of an (H, W) grey (values as they are) or (H, W, 3) RGB uint8 image."""
    pixels = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else np.ascontiguousarray(image, np.uint8)
    ok, png = cv2.imencode(".png", pixels)
    if not ok:
        raise SstsError("PNG encoding of an image failed")
    return bytes(png.tobytes())


def encode_jpeg(image_rgb: NDArray[np.uint8], quality: int = JPEG_QUALITY) -> bytes:
    """A JPEG of an (H, W, 3) RGB uint8 image."""
    ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise SstsError("JPEG encoding of an image failed")
    return bytes(jpg.tobytes())


def encode_mask_png(mask: NDArray[Any]) -> bytes:
    """A (H, W) mask (non-zero is foreground) as a 0/255 single-channel PNG."""
    return encode_png((np.asarray(mask) != 0).astype(np.uint8) * np.uint8(255))


def decode_png(data: bytes) -> NDArray[np.uint8]:
    """A stored single-channel PNG (a mask, a label map) as (H, W) uint8, values as stored.

    Raises:
        SstsError: the bytes are not a PNG.
    """
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise SstsError("a stored mask PNG cannot be decoded")
    decoded: NDArray[np.uint8] = image
    return decoded


def decode_mask_png(data: bytes) -> NDArray[np.uint8]:
    """A 0/255 mask PNG as (H, W) uint8 0/1."""
    return (decode_png(data) >= 128).astype(np.uint8)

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


def mask_filename(frame_index: int) -> str:
    """The file name of a frame's mask: 0-based index on 5 digits, "00042.png"."""
    if frame_index < 0:
        raise ValueError(f"frame indices are 0-based, got {frame_index}")
    return f"{frame_index:05d}.png"

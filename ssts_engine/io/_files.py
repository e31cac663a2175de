"""Files the engine reads and writes whole: text, JSON, the surgery description and the joint
log; and the atomic write every writer here uses (readers never see half a file)."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

from ..errors import JointLogError, SstsError, SurgeryFormatError, VideoError
from ..joints import JointLog, parse_joint_log
from ..surgery import Surgery, parse_surgery

PathLike = str | os.PathLike[str]


Image = NDArray[np.uint8]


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

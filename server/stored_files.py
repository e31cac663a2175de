"""Answers that are a stored file: a label or mask PNG, a trace, a contact sheet, a checkpoint."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol

from fastapi import Response

from .jobs.errors import FrameNotFound
from .storage import Storage


class FrameFile(Protocol):
    """A stored file of one frame of a result (a calibration's label, a segmentation's mask)."""

    @property
    def frame_index(self) -> int: ...

    @property
    def storage_key(self) -> str: ...


def stored_file(storage: Storage, key: str, media_type: str, download_name: str | None = None) -> Response:
    """The file under `key` as the answer; with `download_name`, offered to save under that name."""
    headers = {"Content-Disposition": f'attachment; filename="{download_name}"'} if download_name else None
    return Response(storage.read_bytes(key), media_type=media_type, headers=headers)


def frame_png(storage: Storage, files: Iterable[FrameFile], frame: int, missing: str) -> Response:
    """The PNG of `frame` among a result's `files`; `missing` is the problem's detail where it has none."""
    found = next((f for f in files if f.frame_index == frame), None)
    if found is None:
        raise FrameNotFound(missing)
    return stored_file(storage, found.storage_key, "image/png")

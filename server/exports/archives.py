"""Zip archives of the exports: built in memory, streamed as they are written, or written to a
staging file and sent from it.

Members are stored, not deflated (PNGs and JPEGs are compressed already), with a fixed date,
so that one export always gives the same bytes. An archive written to a stream that cannot
seek carries each member's sizes in a data descriptor after it, which every zip reader takes.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from starlette.responses import StreamingResponse
from starlette.types import Receive, Scope, Send

from ..storage import StagedObject

CHUNK_BYTES = 1 << 20


def zip_info(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.external_attr = 0o100644 << 16
    return info


class _Sink(io.RawIOBase):
    """A writable stream that cannot seek: zipfile then writes each member once, in order."""

    def __init__(self, write: Callable[[bytes], Any]) -> None:
        self._write = write

    def writable(self) -> bool:
        return True

    def write(self, data: Any) -> int:
        self._write(bytes(data))
        return len(data)


def zip_writer(write: Callable[[bytes], Any]) -> zipfile.ZipFile:
    """A zip archive written through `write` as its members are added."""
    return zipfile.ZipFile(_Sink(write), "w", compression=zipfile.ZIP_STORED)


def stream_zip(members: Iterable[tuple[str, bytes]]) -> Iterator[bytes]:
    """The bytes of a zip of `members` (name, data), piece by piece as each member is added."""
    pieces: list[bytes] = []
    with zip_writer(pieces.append) as archive:
        for name, data in members:
            archive.writestr(zip_info(name), data)
            yield b"".join(pieces)
            pieces.clear()
    yield b"".join(pieces)


class StagedFileResponse(StreamingResponse):
    """A body written to a staging file: sent from it with its Content-Length, and the file
    discarded once sent, or once the client has gone."""

    def __init__(self, staged: StagedObject, *, media_type: str, headers: dict[str, str]) -> None:
        self._staged = staged
        path = staged.path
        size = path.stat().st_size
        super().__init__(_read(path), media_type=media_type, headers={**headers, "Content-Length": str(size)})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        try:
            await super().__call__(scope, receive, send)
        finally:
            self._staged.discard()


def _read(path: Path) -> Iterator[bytes]:
    with path.open("rb") as f:
        while piece := f.read(CHUNK_BYTES):
            yield piece

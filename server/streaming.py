"""Upload bodies, streamed into storage: the raw request body or a multipart `file` field.

The body is read in the pieces the ASGI server delivers, regrouped into `chunk_bytes`
pieces, and written to a storage staging file off the event loop; it is never held whole
in memory. Multipart bodies are parsed as they stream (python-multipart's parser, without
Starlette's spooled temporary files), so a file is written once.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any

from fastapi import Depends
from python_multipart.exceptions import MultipartParseError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request

from .auth.deps import BearerToken
from .auth.service import hash_token
from .errors import MultipartInvalid, UploadEmpty, UploadTooLarge
from .limits import UploadTurns
from .storage import StagedObject, Storage

if TYPE_CHECKING:
    from python_multipart.multipart import MultipartCallbacks

FILE_FIELD = "file"
# Other multipart fields are skipped, but their headers are parsed: bound them.
_MAX_PART_HEADERS = 16
_MAX_HEADER_BYTES = 8 * 1024
# What a multipart body may hold besides the file: boundaries, part headers, small fields.
_MULTIPART_SLACK = 64 * 1024


async def _upload_turn(request: Request, token: BearerToken) -> AsyncIterator[None]:
    """One of the token's SSTS_MAX_UPLOADS_PER_TOKEN upload turns, held until the answer is sent."""
    turns: UploadTurns = request.app.state.upload_turns
    with turns.turn(hash_token(token)):
        yield


UploadTurn = Annotated[None, Depends(_upload_turn)]


def upload_body_schema(what: str) -> dict[str, Any]:
    """OpenAPI for a body read as a stream: raw bytes, or a multipart `file` field."""
    binary = {"type": "string", "format": "binary"}
    return {
        "requestBody": {
            "required": True,
            "description": f"The {what}: the raw request body, or the `file` field of a multipart/form-data body.",
            "content": {
                "application/octet-stream": {"schema": binary},
                "multipart/form-data": {
                    "schema": {"type": "object", "properties": {"file": binary}, "required": ["file"]}
                },
            },
        }
    }


@dataclass
class UploadMeta:
    """What the client said about the file (informational only: never used as a path)."""

    filename: str | None = None
    content_type: str | None = None


class UploadBody:
    """The file of an upload request, as chunks; `meta` is filled in as the body is read."""

    def __init__(self, request: Request, *, limit: int, chunk_bytes: int, what: str) -> None:
        self.request = request
        self.limit = limit
        self.chunk_bytes = chunk_bytes
        self.what = what
        self.meta = UploadMeta()
        content_type, options = parse_options_header(request.headers.get("content-type"))
        self.multipart = content_type == b"multipart/form-data"
        self._boundary = options.get(b"boundary")
        if not self.multipart:
            self.meta.content_type = _printable(request.headers.get("content-type"))

    def check_declared_length(self) -> None:
        """Refuse at once a body whose Content-Length is over the limit, before reading it."""
        declared = self.request.headers.get("content-length")
        if declared is None or not declared.isdigit():
            return
        if int(declared) > self.limit + (_MULTIPART_SLACK if self.multipart else 0):
            raise self._too_large(int(declared))

    async def chunks(self) -> AsyncIterator[bytes]:
        """The file's bytes in pieces of about `chunk_bytes`.

        Raises:
            UploadTooLarge: more than `limit` bytes.
            UploadEmpty: no bytes.
            MultipartInvalid: a broken multipart body, or none or several `file` fields.
        """
        source = self._multipart_file() if self.multipart else self._raw()
        buffer = bytearray()
        total = 0
        async for piece in source:
            total += len(piece)
            if total > self.limit:
                raise self._too_large(None)
            buffer += piece
            if len(buffer) >= self.chunk_bytes:
                yield bytes(buffer)
                buffer.clear()
        if total == 0:
            where = f"the multipart field '{FILE_FIELD}'" if self.multipart else "the request body"
            raise UploadEmpty(f"{where} is empty: send the {self.what} file's bytes")
        if buffer:
            yield bytes(buffer)

    async def _raw(self) -> AsyncIterator[bytes]:
        async for piece in self.request.stream():
            if piece:
                yield piece

    async def _multipart_file(self) -> AsyncIterator[bytes]:
        if not self._boundary:
            raise MultipartInvalid("the multipart/form-data Content-Type has no boundary parameter")
        state = _MultipartState()
        parser = MultipartParser(
            self._boundary,
            state.callbacks(),
            max_header_count=_MAX_PART_HEADERS,
            max_header_size=_MAX_HEADER_BYTES,
        )
        received = 0
        try:
            async for piece in self.request.stream():
                received += len(piece)
                if received > self.limit + _MULTIPART_SLACK:
                    raise self._too_large(None)
                parser.write(piece)
                if state.error:
                    raise MultipartInvalid(state.error)
                for data in state.take():
                    yield data
            parser.finalize()
        except MultipartParseError as exc:
            raise MultipartInvalid(f"the multipart/form-data body cannot be parsed ({exc})") from exc
        if state.error:
            raise MultipartInvalid(state.error)
        for data in state.take():
            yield data
        if not state.ended:
            raise MultipartInvalid("the multipart/form-data body ends before its closing boundary (cut short?)")
        if state.files == 0:
            raise MultipartInvalid(
                f"the multipart/form-data body has no '{FILE_FIELD}' field; send the {self.what} as the "
                f"'{FILE_FIELD}' field, or as the raw request body"
            )
        self.meta.filename, self.meta.content_type = state.filename, state.content_type

    def _too_large(self, declared: int | None) -> UploadTooLarge:
        size = f" ({declared} bytes declared)" if declared is not None else ""
        return UploadTooLarge(
            f"the {self.what} is larger than this server's limit of {self.limit} bytes{size}; "
            "send a smaller file, or ask the operator to raise the limit",
            limit_bytes=self.limit,
        )


class _MultipartState:
    """Callbacks of python-multipart's parser that keep only the `file` field's bytes."""

    def __init__(self) -> None:
        self.pending: list[bytes] = []
        self.in_file = False
        self.files = 0
        self.ended = False
        self.error: str | None = None
        self.filename: str | None = None
        self.content_type: str | None = None
        self._headers: dict[bytes, bytes] = {}
        self._field = b""
        self._value = b""

    def callbacks(self) -> MultipartCallbacks:
        return {
            "on_part_begin": self._part_begin,
            "on_header_field": self._header_field,
            "on_header_value": self._header_value,
            "on_header_end": self._header_end,
            "on_headers_finished": self._headers_finished,
            "on_part_data": self._part_data,
            "on_part_end": self._part_end,
            "on_end": self._end,
        }

    def take(self) -> list[bytes]:
        out, self.pending = self.pending, []
        return out

    def _part_begin(self) -> None:
        self._headers = {}
        self.in_file = False

    def _header_field(self, data: bytes, start: int, end: int) -> None:
        self._field += data[start:end]

    def _header_value(self, data: bytes, start: int, end: int) -> None:
        self._value += data[start:end]

    def _header_end(self) -> None:
        self._headers[self._field.lower()] = self._value
        self._field, self._value = b"", b""

    def _headers_finished(self) -> None:
        _, options = parse_options_header(self._headers.get(b"content-disposition"))
        if options.get(b"name") != FILE_FIELD.encode():
            return
        self.files += 1
        if self.files > 1:
            self.error = f"the multipart/form-data body has {self.files} '{FILE_FIELD}' fields; send exactly one"
            return
        self.in_file = True
        raw_name = options.get(b"filename")
        if raw_name:
            # Informational: the last path component, printable, bounded.
            name = raw_name.decode("utf-8", "replace").replace("\\", "/").rsplit("/", 1)[-1]
            self.filename = "".join(c for c in name if c.isprintable())[:255] or None
        content_type = self._headers.get(b"content-type")
        if content_type:
            self.content_type = _printable(content_type.decode("latin-1"))

    def _part_data(self, data: bytes, start: int, end: int) -> None:
        if self.in_file and self.error is None:
            self.pending.append(data[start:end])

    def _part_end(self) -> None:
        self.in_file = False

    def _end(self) -> None:
        self.ended = True


def _printable(value: str | None) -> str | None:
    """A client's content type as stored: informational, printable, bounded."""
    if value is None:
        return None
    return "".join(c for c in value if c.isprintable())[:200] or None


async def stage(storage: Storage, body: UploadBody) -> StagedObject:
    """Write the upload's bytes to a staging file of `storage` (discarded if anything fails).

    The next chunk is received while a thread writes (and hashes) the one before: awaiting each
    write before reading on would leave the socket unread meanwhile (uvicorn stops reading past
    64 kB buffered), so receiving and writing took turns on one core (docs/benchmarks.md).
    One write at a time: the staged object is not written by two threads at once."""
    body.check_declared_length()
    staged = await run_in_threadpool(storage.stage)
    writing: asyncio.Future[None] | None = None
    try:
        async for chunk in body.chunks():
            if writing is not None:
                await writing
            writing = asyncio.ensure_future(run_in_threadpool(staged.write, chunk))
        if writing is not None:
            await writing
    except BaseException:
        if writing is not None and not writing.done():
            with contextlib.suppress(BaseException):
                await asyncio.shield(writing)  # the thread finishes before the file is discarded
        staged.discard()
        raise
    return staged

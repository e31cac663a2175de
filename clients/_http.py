"""The client's transport: requests with the bearer token, problem+json errors, retries of
idempotent calls, uploads streamed from disk and downloads written atomically."""

from __future__ import annotations

import contextlib
import mimetypes
import os
import secrets
import tempfile
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import httpx

from .errors import ApiError, ClientError, ConnectionFailed

CHUNK_BYTES = 1024 * 1024
# Calls that may be sent again when the connection failed or a proxy answered 502/503/504.
_IDEMPOTENT = frozenset({"GET", "HEAD", "OPTIONS"})
_RETRY_STATUS = frozenset({502, 503, 504})
# An upload is decoded whole by the server before it answers: no read timeout.
_UPLOAD_READ_TIMEOUT = None

Params = Mapping[str, str | int | float | None]


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _read_umask()


class Transport:
    """One httpx.Client bound to the service's base URL and token."""

    def __init__(
        self,
        base_url: str,
        token: str | None,
        *,
        timeout: float,
        retries: int,
        http_client: httpx.Client | None,
    ) -> None:
        self.base_url = base_url.rstrip("/")
        self.timeout = timeout
        self.retries = retries
        self._owns_client = http_client is None
        self._http = http_client or httpx.Client(timeout=timeout)
        self._headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._headers["User-Agent"] = "ssts-client/0.1"

    def close(self) -> None:
        if self._owns_client:
            self._http.close()

    def url(self, path: str) -> str:
        return self.base_url + path

    def request(
        self,
        method: str,
        path: str,
        *,
        params: Params | None = None,
        json: Any = None,
        content: bytes | Iterator[bytes] | None = None,
        headers: Mapping[str, str] | None = None,
        timeout: httpx.Timeout | None = None,
    ) -> httpx.Response:
        """Send one request; any error answer raises ApiError, a failed connection ConnectionFailed."""
        attempts = 1 + (self.retries if method in _IDEMPOTENT else 0)
        for attempt in range(attempts):
            last = attempt == attempts - 1
            try:
                response = self._http.request(
                    method,
                    self.url(path),
                    params=_clean(params),
                    json=json,
                    content=content,
                    headers={**self._headers, **(headers or {})},
                    timeout=timeout or self.timeout,
                )
            except httpx.TransportError as exc:
                if last:
                    raise self._connection_failed(exc, path) from exc
            else:
                if response.status_code not in _RETRY_STATUS or last:
                    if response.is_error:
                        raise ApiError.from_response(response)
                    return response
            time.sleep(0.25 * 2**attempt)
        raise AssertionError("unreachable")  # pragma: no cover

    def json(self, method: str, path: str, **kwargs: Any) -> Any:
        response = self.request(method, path, **kwargs)
        try:
            return response.json()
        except ValueError as exc:
            raise ClientError(
                f"the answer to {method} {response.request.url} is not JSON; is {self.base_url} an SSTS server?"
            ) from exc

    def upload(self, path: str, file: str | os.PathLike[str], *, params: Params | None = None) -> Any:
        """PUT the file at `file` as the multipart `file` field, streamed from disk.

        The body is a generator read in CHUNK_BYTES pieces, with its Content-Length computed
        up front (the server refuses an over-limit body at once from it); the file's name and
        type travel in the part's headers.
        """
        source = Path(file)
        if not source.is_file():
            raise FileNotFoundError(f"no file {source}")
        size = source.stat().st_size
        boundary = "ssts-" + secrets.token_hex(16)
        content_type = mimetypes.guess_type(source.name)[0] or "application/octet-stream"
        head = (
            f"--{boundary}\r\n"
            f'Content-Disposition: form-data; name="file"; filename="{_quote(source.name)}"\r\n'
            f"Content-Type: {content_type}\r\n\r\n"
        ).encode()
        tail = f"\r\n--{boundary}--\r\n".encode()

        def body() -> Iterator[bytes]:
            yield head
            sent = 0
            with source.open("rb") as f:
                while sent < size:
                    piece = f.read(min(CHUNK_BYTES, size - sent))
                    if not piece:
                        raise OSError(f"{source} shrank while it was being uploaded ({sent} of {size} bytes sent)")
                    sent += len(piece)
                    yield piece
            yield tail

        headers = {
            "Content-Type": f"multipart/form-data; boundary={boundary}",
            "Content-Length": str(len(head) + size + len(tail)),
        }
        timeout = httpx.Timeout(self.timeout, read=_UPLOAD_READ_TIMEOUT)
        return self.json("PUT", path, params=params, content=body(), headers=headers, timeout=timeout)

    def put_body(
        self, path: str, body: bytes | str | os.PathLike[str], content_type: str, *, params: Params | None = None
    ) -> Any:
        """PUT `body` as the request's whole body: bytes as they are, a path's file streamed
        from disk in CHUNK_BYTES pieces with its Content-Length up front. No read timeout: the
        server reads the whole body before it answers."""
        headers = {"Content-Type": content_type}
        content: bytes | Iterator[bytes]
        if isinstance(body, bytes):
            content = body
        else:
            source = Path(body)
            if not source.is_file():
                raise FileNotFoundError(f"no file {source}")
            size = source.stat().st_size
            content = _chunks(source, size)
            headers["Content-Length"] = str(size)
        timeout = httpx.Timeout(self.timeout, read=_UPLOAD_READ_TIMEOUT)
        return self.json("PUT", path, params=params, content=content, headers=headers, timeout=timeout)

    def download(self, path: str, target: str | os.PathLike[str], *, params: Params | None = None) -> Path:
        """GET `path` into the file `target`: streamed to a temporary file beside it, then
        renamed over it, so `target` is either the whole answer or untouched."""
        out = Path(target)
        if out.is_dir():
            raise IsADirectoryError(f"{out} is a folder; give the file to write")
        request = self._http.build_request(
            "GET", self.url(path), params=_clean(params), headers=self._headers, timeout=self.timeout
        )
        try:
            response = self._http.send(request, stream=True)
        except httpx.TransportError as exc:
            raise self._connection_failed(exc, path) from exc
        try:
            if response.is_error:
                response.read()
                raise ApiError.from_response(response)
            with atomic_file(out) as f:
                try:
                    for piece in response.iter_bytes(CHUNK_BYTES):
                        f.write(piece)
                except httpx.TransportError as exc:
                    raise self._connection_failed(exc, path, during="the download") from exc
        finally:
            response.close()
        return out

    def _connection_failed(self, exc: httpx.TransportError, path: str, during: str = "") -> ConnectionFailed:
        url = self.url(path)
        reason = str(exc) or type(exc).__name__
        if isinstance(exc, httpx.TimeoutException):
            message = f"no answer from the SSTS server at {url} within {self.timeout:g} s ({reason})"
        elif isinstance(exc, httpx.ConnectError):
            message = (
                f"cannot connect to the SSTS server at {self.base_url} ({reason}); is it running? "
                "Set the address with --url or SSTS_URL"
            )
        else:
            message = f"the connection to the SSTS server at {url} failed" + (f" during {during}" if during else "")
            message += f" ({reason})"
        return ConnectionFailed(message, url)


def _chunks(source: Path, size: int) -> Iterator[bytes]:
    """The first `size` bytes of `source`, CHUNK_BYTES at a time; an error if it is shorter."""
    sent = 0
    with source.open("rb") as f:
        while sent < size:
            piece = f.read(min(CHUNK_BYTES, size - sent))
            if not piece:
                raise OSError(f"{source} shrank while it was being sent ({sent} of {size} bytes sent)")
            sent += len(piece)
            yield piece


@contextlib.contextmanager
def atomic_file(target: Path) -> Iterator[IO[bytes]]:
    """A binary file that becomes `target` when the block ends without error; on an error the
    temporary file is removed and `target` is left as it was."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".part")
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes it private; give it a new file's mode
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _clean(params: Params | None) -> dict[str, str | int | float] | None:
    """Query parameters without the ones left out (None)."""
    if params is None:
        return None
    return {k: v for k, v in params.items() if v is not None}


def _quote(name: str) -> str:
    """A file name for a multipart header, escaped as browsers do (WHATWG's form encoding)."""
    return name.replace("\r", "%0D").replace("\n", "%0A").replace('"', "%22")

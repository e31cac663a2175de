"""Where the service keeps files: a small interface, and a local folder behind it.

Files are content-addressed: a file's key is `sha256/ab/cdef...` (its SHA-256 in hex, the
first two digits as a folder), so keys are never built from user input and equal content
is stored once. A file is written in two steps: `stage()` opens a local staging file that
takes the bytes (and that validation can read, e.g. to decode a video), then `commit()`
moves it under its key atomically, or `discard()` drops it. An S3-compatible store fits
the same interface: stage locally, commit by uploading, `local_path` by downloading.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Protocol

_KEY = re.compile(r"sha256/[0-9a-f]{2}/[0-9a-f]{62}")


class StorageError(Exception):
    """A key that is not one of ours, or a missing file."""


@dataclass(frozen=True)
class StoredObject:
    """A file in storage: its key, size in bytes and SHA-256 (hex)."""

    key: str
    size: int
    sha256: str


def key_for(sha256_hex: str) -> str:
    return f"sha256/{sha256_hex[:2]}/{sha256_hex[2:]}"


def check_key(key: str) -> str:
    """`key` if it is a well-formed content key; the only keys a path is ever built from."""
    if not _KEY.fullmatch(key):
        raise StorageError(f"not a storage key: {key!r}")
    return key


class StagedObject(Protocol):
    """A file being written. Write chunks, then `commit()` or `discard()` (idempotent)."""

    @property
    def path(self) -> Path:
        """The local file holding what was written so far (for validation before commit)."""
        ...

    @property
    def size(self) -> int: ...

    def write(self, chunk: bytes) -> None: ...

    def sync(self) -> None:
        """Make what was written durable now (safe beside readers of `path`), so that `commit`
        has little left to do: callers overlap it with validating the file."""
        ...

    def commit(self) -> tuple[StoredObject, bool]:
        """Store the bytes under their key; also says whether the key is new (False: deduplicated)."""
        ...

    def discard(self) -> None: ...


class Storage(Protocol):
    def stage(self) -> StagedObject: ...

    def put_stream(self, chunks: Iterable[bytes]) -> StoredObject: ...

    def put_bytes(self, data: bytes) -> StoredObject: ...

    def open(self, key: str) -> BinaryIO: ...

    def read_bytes(self, key: str) -> bytes: ...

    def exists(self, key: str) -> bool: ...

    def delete(self, key: str) -> None:
        """Remove the file; a missing file is not an error."""
        ...

    def local_path(self, key: str) -> contextlib.AbstractContextManager[Path]:
        """A local file with the object's bytes, valid inside the `with` block (read it, never write it)."""
        ...

    def check(self) -> None:
        """Raise if the store cannot be written (readiness)."""
        ...


class LocalStorage:
    """Files in a folder: `ROOT/sha256/ab/cdef...`, staged in `ROOT/.staging` (same file system)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.staging_dir = self.root / ".staging"

    def stage(self) -> _LocalStaged:
        self.staging_dir.mkdir(parents=True, exist_ok=True)
        return _LocalStaged(self)

    def put_stream(self, chunks: Iterable[bytes]) -> StoredObject:
        staged = self.stage()
        try:
            for chunk in chunks:
                staged.write(chunk)
            stored, _ = staged.commit()
            return stored
        finally:
            staged.discard()

    def put_bytes(self, data: bytes) -> StoredObject:
        return self.put_stream([data])

    def path_of(self, key: str) -> Path:
        return self.root / check_key(key)

    def open(self, key: str) -> BinaryIO:
        try:
            return self.path_of(key).open("rb")
        except FileNotFoundError as exc:
            raise StorageError(f"no stored file {key}") from exc

    def read_bytes(self, key: str) -> bytes:
        with self.open(key) as f:
            return f.read()

    def exists(self, key: str) -> bool:
        return self.path_of(key).is_file()

    def delete(self, key: str) -> None:
        path = self.path_of(key)
        path.unlink(missing_ok=True)
        with contextlib.suppress(OSError):  # the folder is shared with other keys: keep it if not empty
            path.parent.rmdir()

    @contextlib.contextmanager
    def local_path(self, key: str) -> Iterator[Path]:
        path = self.path_of(key)
        if not path.is_file():
            raise StorageError(f"no stored file {key}")
        yield path

    def check(self) -> None:
        self.staging_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=self.staging_dir):
            pass

    def files(self) -> list[str]:
        """Every stored key and staging file name (for tests and maintenance)."""
        if not self.root.is_dir():
            return []
        return sorted(str(p.relative_to(self.root)) for p in self.root.rglob("*") if p.is_file())


class _LocalStaged:
    def __init__(self, storage: LocalStorage) -> None:
        self._storage = storage
        fd, name = tempfile.mkstemp(dir=storage.staging_dir, prefix="upload-", suffix=".part")
        self._file: BinaryIO | None = os.fdopen(fd, "wb")
        self._path = Path(name)
        self._hash = hashlib.sha256()
        self._size = 0

    @property
    def path(self) -> Path:
        if self._file is not None:
            self._file.flush()
        return self._path

    @property
    def size(self) -> int:
        return self._size

    def write(self, chunk: bytes) -> None:
        if self._file is None:
            raise StorageError("write after commit or discard")
        self._file.write(chunk)
        self._hash.update(chunk)
        self._size += len(chunk)

    def sync(self) -> None:
        if self._file is None:
            raise StorageError("sync after commit or discard")
        self._file.flush()
        os.fsync(self._file.fileno())

    def commit(self) -> tuple[StoredObject, bool]:
        if self._file is None:
            raise StorageError("commit after commit or discard")
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        self._file = None
        digest = self._hash.hexdigest()
        stored = StoredObject(key=key_for(digest), size=self._size, sha256=digest)
        target = self._storage.path_of(stored.key)
        created = not target.exists()
        target.parent.mkdir(parents=True, exist_ok=True)
        # Rename even over an existing copy: same bytes, and the file is then surely whole.
        os.replace(self._path, target)
        return stored, created

    def discard(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        self._path.unlink(missing_ok=True)


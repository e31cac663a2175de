"""Where the service keeps files: a small interface, and a local folder behind it.

Files are content-addressed: a file's key is `sha256/ab/cdef...` (its SHA-256 in hex, the
first two digits as a folder), so keys are never built from user input and equal content
is stored once. A file is written in two steps: `stage()` opens a local staging file that
takes the bytes (and that validation can read, e.g. to decode a video), then `commit()`
moves it under its key atomically, or `discard()` drops it. An S3-compatible store fits
the same interface: stage locally, commit by uploading, `local_path` by downloading.

Staging files of a process that died (SIGKILL, power loss) are swept when a process opens
the storage (`sweep_staging`, at every start of an API process or worker). Several processes,
on one machine or several, may share the folder, so age alone cannot tell a dead upload from a
live one that is slow (a trickling upload writes nothing until a chunk fills): each writer holds
an exclusive `flock` on its staging file while it writes, and the kernel drops it when the
writer dies. A staging file whose lock can be taken has no live writer and is removed; anything
else in the staging folder (a frame archive's conversion folder) is removed once untouched for
`STALE_STAGING_S`. Files are 0600 and folders 0700 (server/private_files.py).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import logging
import os
import re
import shutil
import tempfile
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Protocol

from .private_files import private_folder

_KEY = re.compile(r"sha256/[0-9a-f]{2}/[0-9a-f]{62}")
STAGING_PREFIX, STAGING_SUFFIX = "upload-", ".part"
# What in the staging folder is not a locked staging file (a frame archive's conversion folder)
# is removed once nothing in it changed for this long: longer than any conversion takes.
STALE_STAGING_S = 6 * 3600.0

log = logging.getLogger("ssts.server")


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

    def put_new(self, data: bytes) -> tuple[StoredObject, bool]:
        """Store `data`; True when this call created the file (False: the store held those bytes)."""
        ...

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

    def sweep_staging(self) -> int:
        """Remove what dead processes left in the staging area; returns how many entries went."""
        ...


class LocalStorage:
    """Files in a folder: `ROOT/sha256/ab/cdef...`, staged in `ROOT/.staging` (same file system)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self.staging_dir = self.root / ".staging"

    def stage(self) -> _LocalStaged:
        private_folder(self.staging_dir)
        return _LocalStaged(self)

    def put_stream(self, chunks: Iterable[bytes]) -> StoredObject:
        return self._put(chunks)[0]

    def put_bytes(self, data: bytes) -> StoredObject:
        return self._put([data])[0]

    def put_new(self, data: bytes) -> tuple[StoredObject, bool]:
        return self._put([data])

    def _put(self, chunks: Iterable[bytes]) -> tuple[StoredObject, bool]:
        staged = self.stage()
        try:
            for chunk in chunks:
                staged.write(chunk)
            return staged.commit()
        finally:
            staged.discard()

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
        private_folder(self.staging_dir)
        with tempfile.TemporaryFile(dir=self.staging_dir):
            pass

    def sweep_staging(self, stale_s: float = STALE_STAGING_S) -> int:
        if not self.staging_dir.is_dir():
            return 0
        removed = 0
        for entry in self.staging_dir.iterdir():
            try:
                gone = _sweep_entry(entry, stale_s)
            except OSError as exc:  # another process removed or is removing it
                log.debug("staging entry %s not swept: %s", entry.name, exc)
                continue
            removed += gone
        if removed:
            log.info("removed %d staging file(s) left by processes that died mid-upload", removed)
        return removed

    def files(self) -> list[str]:
        """Every stored key and staging file name (for tests and maintenance)."""
        if not self.root.is_dir():
            return []
        return sorted(str(p.relative_to(self.root)) for p in self.root.rglob("*") if p.is_file())


def _sweep_entry(entry: Path, stale_s: float) -> bool:
    """Remove `entry` of the staging folder if no live process can be writing it."""
    if entry.name.startswith(STAGING_PREFIX) and entry.name.endswith(STAGING_SUFFIX) and entry.is_file():
        fd = os.open(entry, os.O_RDONLY)
        try:
            if not _try_lock(fd):
                return False  # a live writer holds it
            if _same_file(fd, entry):
                entry.unlink()
                return True
            return False
        except _LocksUnsupported:
            pass  # a file system without flock: only age tells
        finally:
            os.close(fd)
    if time.time() - _last_change(entry) < stale_s:
        return False
    if entry.is_dir() and not entry.is_symlink():
        shutil.rmtree(entry)
    else:
        entry.unlink()
    return True


class _LocksUnsupported(Exception):
    pass


def _try_lock(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    except OSError as exc:
        if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
            raise _LocksUnsupported from exc
        raise
    return True


def _same_file(fd: int, path: Path) -> bool:
    """Whether `path` still names the open file `fd` (a commit may have renamed it meanwhile)."""
    try:
        named = os.stat(path)
    except FileNotFoundError:
        return False
    held = os.fstat(fd)
    return (named.st_dev, named.st_ino) == (held.st_dev, held.st_ino)


def _last_change(entry: Path) -> float:
    """The newest modification time of `entry` and, for a folder, of anything inside it."""
    newest = entry.lstat().st_mtime
    if entry.is_dir() and not entry.is_symlink():
        for inner in entry.rglob("*"):
            with contextlib.suppress(OSError):
                newest = max(newest, inner.lstat().st_mtime)
    return newest


def _locked_staging_file(folder: Path) -> tuple[int, Path]:
    """A new staging file (0600), locked: a sweep that opened it between its creation and the lock
    may have removed it, so the lock is taken again on a new file until the name is still ours."""
    while True:
        fd, name = tempfile.mkstemp(dir=folder, prefix=STAGING_PREFIX, suffix=STAGING_SUFFIX)
        path = Path(name)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
        except OSError as exc:
            if exc.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.ENOSYS, errno.EINVAL):
                return fd, path  # no locks here: the sweep goes by age
            os.close(fd)
            path.unlink(missing_ok=True)
            raise
        if _same_file(fd, path):
            return fd, path
        os.close(fd)


class _LocalStaged:
    def __init__(self, storage: LocalStorage) -> None:
        self._storage = storage
        fd, self._path = _locked_staging_file(storage.staging_dir)
        self._file: BinaryIO | None = os.fdopen(fd, "wb")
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
        digest = self._hash.hexdigest()
        stored = StoredObject(key=key_for(digest), size=self._size, sha256=digest)
        target = self._storage.path_of(stored.key)
        created = not target.exists()
        private_folder(target.parent)
        # Rename even over an existing copy: same bytes, and the file is then surely whole. Renamed
        # while still open, so still locked: a sweep never sees it unlocked under its staging name.
        os.replace(self._path, target)
        self._file.close()
        self._file = None
        return stored, created

    def discard(self) -> None:
        if self._file is not None:
            # Unlinked before the lock goes with the close: a sweep never removes it from under us.
            self._path.unlink(missing_ok=True)
            self._file.close()
            self._file = None
        self._path.unlink(missing_ok=True)


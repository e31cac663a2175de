"""The service's data is its own: folders it makes are 0700, files 0600, whatever the umask.

The database, the queue, the stored uploads and the signing key hold patients' recordings
and secrets; another account on the machine has no business reading them.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

FOLDER_MODE = 0o700
FILE_MODE = 0o600


def private_folder(path: Path) -> Path:
    """`path` as a folder, every level this call creates made 0700 (existing ones are left as they are)."""
    missing: list[Path] = []
    level = Path(path)
    while not level.exists():
        missing.append(level)
        level = level.parent
    for folder in reversed(missing):
        with contextlib.suppress(FileExistsError):  # another process made it at the same moment
            folder.mkdir(mode=FOLDER_MODE)
    return Path(path)


def private_file(path: Path) -> Path:
    """`path` as a file, made empty and 0600 if missing: for files that a library creates with the
    umask's mode (SQLite), created here first so that they are never readable by others.

    Raises:
        FileNotFoundError: its folder does not exist (made by the caller, or a misconfiguration to report).
    """
    with contextlib.suppress(FileExistsError):
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, FILE_MODE))
    return Path(path)

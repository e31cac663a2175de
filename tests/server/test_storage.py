"""LocalStorage: content-addressed keys, atomic commits, deduplication, no path from outside, the sweep of
what dead writers left in staging, private modes."""

import hashlib
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from server.storage import STALE_STAGING_S, LocalStorage, StorageError, check_key, key_for


def test_put_stream_stores_by_content_hash(tmp_path: Path) -> None:
    storage = LocalStorage(tmp_path / "store")
    chunks = [b"abc" * 1000, b"", b"def" * 5000]
    data = b"".join(chunks)
    stored = storage.put_stream(iter(chunks))
    digest = hashlib.sha256(data).hexdigest()
    assert stored.sha256 == digest
    assert stored.size == len(data)
    assert stored.key == f"sha256/{digest[:2]}/{digest[2:]}"
    assert (tmp_path / "store" / stored.key).read_bytes() == data
    assert storage.read_bytes(stored.key) == data
    with storage.local_path(stored.key) as path:
        assert path.read_bytes() == data
    assert storage.files() == [stored.key]  # no staging file left


def test_staged_bytes_are_invisible_until_commit(tmp_path: Path) -> None:
    storage = LocalStorage(tmp_path)
    staged = storage.stage()
    staged.write(b"half")
    key = key_for(hashlib.sha256(b"half").hexdigest())
    assert staged.path.read_bytes() == b"half"  # validation can read it
    assert not storage.exists(key)
    stored, created = staged.commit()
    assert created and stored.key == key and storage.exists(key)
    assert not staged.path.exists()
    staged.discard()  # after commit: nothing to do
    assert storage.exists(key)


def test_equal_content_is_stored_once(tmp_path: Path) -> None:
    storage = LocalStorage(tmp_path)
    first = storage.stage()
    first.write(b"same")
    a, created_a = first.commit()
    second = storage.stage()
    second.write(b"same")
    b, created_b = second.commit()
    assert a == b
    assert (created_a, created_b) == (True, False)
    assert storage.files() == [a.key]


def test_discard_leaves_nothing(tmp_path: Path) -> None:
    storage = LocalStorage(tmp_path)
    staged = storage.stage()
    staged.write(b"x" * 100)
    staged.discard()
    staged.discard()
    assert storage.files() == []
    with pytest.raises(StorageError):
        staged.write(b"more")


def test_delete_removes_the_file_and_tolerates_a_missing_one(tmp_path: Path) -> None:
    storage = LocalStorage(tmp_path)
    stored = storage.put_bytes(b"gone soon")
    storage.delete(stored.key)
    assert not storage.exists(stored.key)
    storage.delete(stored.key)
    assert storage.files() == []
    with pytest.raises(StorageError, match="no stored file"):
        storage.read_bytes(stored.key)


@pytest.mark.parametrize(
    "key",
    ["../etc/passwd", "sha256/../../etc/passwd", "/etc/passwd", "sha256/ab/" + "0" * 61, "SHA256/AB/" + "A" * 62, ""],
)
def test_only_content_keys_reach_the_file_system(tmp_path: Path, key: str) -> None:
    storage = LocalStorage(tmp_path)
    with pytest.raises(StorageError, match="not a storage key"):
        check_key(key)
    for call in (storage.open, storage.delete, storage.exists, storage.read_bytes):
        with pytest.raises(StorageError, match="not a storage key"):
            call(key)


def test_check_passes_on_a_writable_folder_and_fails_otherwise(tmp_path: Path) -> None:
    LocalStorage(tmp_path / "ok").check()
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(OSError):
        LocalStorage(blocker).check()


def _staging_entries(storage: LocalStorage) -> list[str]:
    return sorted(p.name for p in storage.staging_dir.iterdir()) if storage.staging_dir.is_dir() else []


def test_sweep_removes_the_staging_file_of_a_process_that_died_mid_write(tmp_path: Path) -> None:
    """A child writes half an upload and is SIGKILLed: its lock died with it, so the sweep removes it."""
    storage = LocalStorage(tmp_path)
    code = (
        "import sys, time\n"
        "from pathlib import Path\n"
        "from server.storage import LocalStorage\n"
        f"staged = LocalStorage(Path({str(tmp_path)!r})).stage()\n"
        "staged.write(b'half an upload')\n"
        "staged.sync()\n"
        "print(staged.path, flush=True)\n"
        "time.sleep(600)\n"
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None
        part = Path(child.stdout.readline().strip())
        assert part.read_bytes() == b"half an upload"
        assert storage.sweep_staging() == 0  # its writer is alive: kept
        assert part.exists()
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    assert part.exists()  # what SIGKILL leaves behind
    assert storage.sweep_staging() == 1
    assert _staging_entries(storage) == []


def test_sweep_keeps_live_staging_files_however_old(tmp_path: Path) -> None:
    """A slow upload that has not written for hours is still live: the lock, not the age, decides."""
    storage = LocalStorage(tmp_path)
    live = storage.stage()
    live.write(b"slow")
    hours_ago = time.time() - 10 * STALE_STAGING_S
    os.utime(live.path, (hours_ago, hours_ago))
    assert storage.sweep_staging() == 0
    assert live.path.exists()
    stored, _ = live.commit()  # the upload goes on as if nothing happened
    assert storage.read_bytes(stored.key) == b"slow"


def test_sweep_removes_other_staging_entries_only_once_stale(tmp_path: Path) -> None:
    """A frame archive's conversion folder has no lock: kept while recent, removed once stale."""
    storage = LocalStorage(tmp_path)
    storage.stage().discard()
    folder = storage.staging_dir / "frames-abc"
    folder.mkdir()
    (folder / "video.mkv").write_bytes(b"frames")
    assert storage.sweep_staging() == 0
    assert _staging_entries(storage) == ["frames-abc"]
    old = time.time() - STALE_STAGING_S - 60
    for path in (folder / "video.mkv", folder):
        os.utime(path, (old, old))
    assert storage.sweep_staging() == 1
    assert _staging_entries(storage) == []


def test_files_are_0600_and_folders_0700_whatever_the_umask(tmp_path: Path) -> None:
    previous = os.umask(0o022)
    try:
        storage = LocalStorage(tmp_path / "store")
        staged = storage.stage()
        staged.write(b"private")
        assert stat.S_IMODE(staged.path.stat().st_mode) == 0o600
        stored, _ = staged.commit()
    finally:
        os.umask(previous)
    path = storage.path_of(stored.key)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    for folder in (storage.root, storage.staging_dir, storage.root / "sha256", path.parent):
        assert stat.S_IMODE(folder.stat().st_mode) == 0o700, folder

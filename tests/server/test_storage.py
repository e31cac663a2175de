"""LocalStorage: content-addressed keys, atomic commits, deduplication, no path from outside."""

import hashlib
from pathlib import Path

import pytest

from server.storage import LocalStorage, StorageError, check_key, key_for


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

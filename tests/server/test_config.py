"""Settings: embedded defaults under the data folder, every field from an SSTS_ variable."""

from pathlib import Path

import pytest

from server.config import GiB, Settings


def test_defaults_live_in_the_data_folder(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    for name in ("SSTS_DATA_DIR", "SSTS_DATABASE_URL", "SSTS_STORAGE_DIR", "SSTS_QUEUE_URL", "SSTS_MAX_UPLOAD_BYTES"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.chdir(tmp_path)
    settings = Settings()
    assert settings.data_dir == Path("ssts-data")
    assert settings.database_url == "sqlite:///ssts-data/ssts.sqlite3"
    assert settings.storage_dir == Path("ssts-data/storage")
    assert settings.max_upload_bytes == 4 * GiB
    assert settings.queue_url is None


def test_data_dir_moves_the_database_and_storage(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("SSTS_DATABASE_URL", raising=False)
    monkeypatch.delenv("SSTS_STORAGE_DIR", raising=False)
    monkeypatch.setenv("SSTS_DATA_DIR", str(tmp_path / "d"))
    settings = Settings()
    assert settings.database_url == f"sqlite:///{tmp_path / 'd' / 'ssts.sqlite3'}"
    assert settings.storage_dir == tmp_path / "d" / "storage"


def test_environment_overrides(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("SSTS_DATABASE_URL", "postgresql://me@db:5432/ssts")
    monkeypatch.setenv("SSTS_STORAGE_DIR", str(tmp_path / "s"))
    monkeypatch.setenv("SSTS_MAX_UPLOAD_BYTES", "1000")
    monkeypatch.setenv("SSTS_QUEUE_URL", "redis://127.0.0.1:6379/0")
    settings = Settings()
    # The driver we ship is named, so SQLAlchemy does not look for psycopg2.
    assert settings.database_url == "postgresql+psycopg://me@db:5432/ssts"
    assert settings.storage_dir == tmp_path / "s"
    assert settings.max_upload_bytes == 1000
    assert settings.queue_url == "redis://127.0.0.1:6379/0"


def test_a_bad_value_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SSTS_MAX_UPLOAD_BYTES", "0")
    with pytest.raises(ValueError, match="max_upload_bytes"):
        Settings()


def test_job_settings_are_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SSTS_JOB_LEASE_S", "5")
    monkeypatch.setenv("SSTS_JOB_HEARTBEAT_S", "5")
    with pytest.raises(ValueError, match="SSTS_JOB_HEARTBEAT_S"):
        Settings()
    monkeypatch.setenv("SSTS_JOB_HEARTBEAT_S", "1")
    monkeypatch.setenv("SSTS_QUEUE_URL", "amqp://rabbit")
    with pytest.raises(ValueError, match="redis://"):
        Settings()

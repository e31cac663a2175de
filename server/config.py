"""The service's one configuration object, read from `SSTS_*` environment variables.

The embedded defaults need nothing set: a SQLite file and a storage folder under
`SSTS_DATA_DIR`. A deployment points `SSTS_DATABASE_URL` at PostgreSQL and
`SSTS_STORAGE_DIR` at shared storage.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

MiB = 1024 * 1024
GiB = 1024 * MiB


def _default_database_url(data: dict[str, Any]) -> str:
    return f"sqlite:///{Path(data['data_dir']) / 'ssts.sqlite3'}"


def _default_storage_dir(data: dict[str, Any]) -> Path:
    return Path(data["data_dir"]) / "storage"


class Settings(BaseSettings):
    """Every setting of the server and the `ssts token|db|serve` commands.

    `database_url` and `storage_dir` default to places inside `data_dir`, so setting
    `SSTS_DATA_DIR` alone moves everything.
    """

    model_config = SettingsConfigDict(env_prefix="SSTS_", extra="ignore", frozen=True)

    data_dir: Path = Field(
        default=Path("./ssts-data"),
        description="Folder of the embedded database and the default storage folder.",
    )
    database_url: str = Field(
        default_factory=_default_database_url,
        description="SQLAlchemy URL: sqlite:///PATH (embedded) or postgresql+psycopg://USER@HOST:PORT/DB.",
    )
    storage_dir: Path = Field(
        default_factory=_default_storage_dir,
        description="Folder of the stored files (videos, joint logs, masks, checkpoints), by content hash.",
    )
    queue_url: str | None = Field(
        default=None,
        description=(
            "Job queue (used from the jobs slice of issue 4 on): unset for the embedded Huey SQLite "
            "queue in data_dir, or redis://HOST:PORT/DB for workers on several machines."
        ),
    )
    max_upload_bytes: int = Field(default=4 * GiB, gt=0, description="Largest video upload accepted, in bytes.")
    max_joint_log_bytes: int = Field(
        default=256 * MiB, gt=0, description="Largest joint log upload accepted, in bytes (it is parsed in memory)."
    )
    upload_chunk_bytes: int = Field(
        default=1 * MiB, gt=0, description="Uploads are written to storage in pieces of this size."
    )
    migrate_on_startup: bool = Field(
        default=True, description="Apply the database migrations (alembic upgrade head) when the server starts."
    )

    @field_validator("database_url")
    @classmethod
    def _known_driver(cls, url: str) -> str:
        if url.startswith("postgresql://") or url.startswith("postgres://"):
            # SQLAlchemy would pick psycopg2, which is not installed: name the driver we ship.
            return "postgresql+psycopg://" + url.split("://", 1)[1]
        return url

"""What a server process holds for its lifetime: settings, the database engine, storage.

The API (`create_app`), the `ssts token|db` commands and, from the jobs slice on, the
workers each build one `Runtime` from `Settings` and pass it down.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from sqlalchemy import Engine

from .config import Settings
from .db import migrate
from .db.engine import SessionFactory, make_engine, make_session_factory
from .storage import LocalStorage, Storage

# A readiness check raises (any exception, its message shown) when its dependency is down.
ReadinessCheck = Callable[[], None]


@dataclass
class Runtime:
    settings: Settings
    engine: Engine
    sessions: SessionFactory
    storage: Storage
    # name -> check, run by GET /readyz; the database and storage are always there, the
    # jobs slice adds the queue.
    readiness_checks: dict[str, ReadinessCheck] = field(default_factory=dict)

    @classmethod
    def from_settings(cls, settings: Settings) -> Runtime:
        if settings.database_url.startswith("sqlite:///"):
            settings.data_dir.mkdir(parents=True, exist_ok=True)
        engine = make_engine(settings.database_url)
        return cls(
            settings=settings,
            engine=engine,
            sessions=make_session_factory(engine),
            storage=LocalStorage(settings.storage_dir),
        )

    def migrate(self) -> None:
        """Bring the database schema to the newest migration (alembic upgrade head)."""
        migrate.upgrade(self.settings.database_url)

    def close(self) -> None:
        self.engine.dispose()

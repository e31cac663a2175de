"""What a server process holds for its lifetime: settings, the database engine, storage.

The API (`create_app`), the `ssts token|db|worker` commands and each worker process build
one `Runtime` from `Settings` and pass it down.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from sqlalchemy import Engine

from .config import Settings
from .db import migrate
from .db.engine import SessionFactory, make_engine, make_session_factory
from .jobs.queue import JobQueue
from .storage import LocalStorage, Storage

# A readiness check raises (any exception, its message shown) when its dependency is down.
ReadinessCheck = Callable[[], None]


@dataclass
class Runtime:
    settings: Settings
    engine: Engine
    sessions: SessionFactory
    storage: Storage
    queue: JobQueue
    # name -> check, run by GET /readyz besides the database and storage (the queue's is here).
    readiness_checks: dict[str, ReadinessCheck] = field(default_factory=dict)

    @classmethod
    def from_settings(cls, settings: Settings) -> Runtime:
        if settings.database_url.startswith("sqlite:///"):
            settings.data_dir.mkdir(parents=True, exist_ok=True)
        engine = make_engine(settings.database_url)
        queue = JobQueue(settings)
        return cls(
            settings=settings,
            engine=engine,
            sessions=make_session_factory(engine),
            storage=LocalStorage(settings.storage_dir),
            queue=queue,
            readiness_checks={"queue": queue.check},
        )

    def migrate(self) -> None:
        """Bring the database schema to the newest migration (alembic upgrade head)."""
        migrate.upgrade(self.settings.database_url)

    def close(self) -> None:
        self.queue.close()
        self.engine.dispose()

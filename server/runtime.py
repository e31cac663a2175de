"""What a server process holds for its lifetime: settings, the database engine, storage.

The API (`create_app`), the `ssts token|db|worker` commands and each worker process build
one `Runtime` from `Settings` and pass it down. Building one also sweeps the staging files that
a process which died mid-upload left behind (server/storage.py says which are safe to remove).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from sqlalchemy import Engine

from .auth.links import LinkSigner, signer_from_settings
from .config import Settings
from .db import migrate
from .db.engine import SessionFactory, make_engine, make_session_factory
from .jobs.queue import JobQueue
from .private_files import private_folder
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
    _signer: LinkSigner | None = field(default=None, init=False, repr=False)
    _signer_lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    @classmethod
    def from_settings(cls, settings: Settings) -> Runtime:
        if settings.database_url.startswith("sqlite:///"):
            private_folder(settings.data_dir)
        engine = make_engine(
            settings.database_url, pool_size=settings.db_pool_size, max_overflow=settings.db_pool_size,
            pool_timeout=settings.db_pool_timeout_s,
        )
        queue = JobQueue(settings)
        storage = LocalStorage(settings.storage_dir)
        storage.sweep_staging()
        return cls(
            settings=settings,
            engine=engine,
            sessions=make_session_factory(engine),
            storage=storage,
            queue=queue,
            readiness_checks={"queue": queue.check},
        )

    def link_signer(self) -> LinkSigner:
        """The signer of frame and mask links; its key is read (or made) on first use, not at start-up,
        so that commands and workers that sign nothing never touch the key file."""
        with self._signer_lock:
            if self._signer is None:
                self._signer = signer_from_settings(self.settings)
            return self._signer

    def migrate(self) -> None:
        """Bring the database schema to the newest migration (alembic upgrade head)."""
        migrate.upgrade(self.settings.database_url)

    def close(self) -> None:
        self.queue.close()
        self.engine.dispose()

"""Engines and sessions: one engine per program, one session per request or task."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from ..private_files import private_file

SessionFactory = sessionmaker[Session]

log = logging.getLogger("ssts.server")


def make_engine(url: str, **kwargs: Any) -> Engine:
    """An engine for `url`; SQLite gets foreign keys on, a busy timeout and WAL journaling, and its
    file is made 0600 (its -wal and -shm files take the database file's mode)."""
    if url.startswith("sqlite"):
        database = make_url(url).database
        if database and database != ":memory:" and not database.startswith("file:"):
            # A missing folder is a wrong URL: SQLite says so on connecting, as without this.
            with contextlib.suppress(FileNotFoundError):
                private_file(Path(database))
        connect_args = {"check_same_thread": False, "timeout": 30}
        engine = create_engine(url, connect_args=connect_args, **kwargs)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
            cursor = dbapi_connection.cursor()
            # SQLite ignores ON DELETE CASCADE unless asked, per connection.
            cursor.execute("PRAGMA foreign_keys=ON")
            # Readers do not block the writer (health checks while an upload commits).
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.close()

        return engine
    connect_args = {"connect_timeout": 5} if url.startswith("postgresql") else {}
    return create_engine(url, pool_pre_ping=True, connect_args=connect_args, **kwargs)


def make_session_factory(engine: Engine) -> SessionFactory:
    # Objects stay readable after commit: responses are built from them after the transaction.
    return sessionmaker(engine, expire_on_commit=False)


def on_commit(session: Session, action: Callable[[], None]) -> None:
    """Run `action` once the session's transaction has committed (e.g. delete files it released)."""
    session.info.setdefault("on_commit", []).append(action)


def on_rollback(session: Session, action: Callable[[], None]) -> None:
    """Run `action` if the session's transaction rolls back (e.g. delete files it had just stored)."""
    session.info.setdefault("on_rollback", []).append(action)


@contextmanager
def transaction(factory: SessionFactory) -> Iterator[Session]:
    """A session whose work is committed at the end of the block, or rolled back on an error.

    Services only flush; this is where commands and tasks commit, and requests through
    `SessionDep` (whose routes may `commit` earlier, server/routing.py). Actions registered with
    `on_commit` / `on_rollback` run afterwards.
    """
    with factory() as session:
        try:
            yield session
            commit(session)
        except BaseException:
            session.rollback()
            session.info.pop("on_commit", None)
            _run(session.info.pop("on_rollback", []))
            raise


def commit(session: Session) -> None:
    """Commit the session's transaction, then run its `on_commit` actions. Its connection goes back
    to the pool; the session stays usable: its objects stay loaded, and a later query begins a new
    transaction. With nothing begun it does nothing."""
    session.commit()
    session.info.pop("on_rollback", None)
    _run(session.info.pop("on_commit", []))


def _run(actions: list[Callable[[], None]]) -> None:
    # The transaction is settled: a failed clean-up must not turn the request into an error.
    for action in actions:
        try:
            action()
        except Exception:
            log.exception("after-transaction action %r failed", action)

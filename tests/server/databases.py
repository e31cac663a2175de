"""Fresh, empty databases for the server tests: a SQLite file, or a PostgreSQL database made and dropped.

PostgreSQL is the one of this machine and CI (127.0.0.1:5432, trust auth); set
SSTS_TEST_POSTGRES_URL to use another server. Each database gets a unique name, so runs
side by side do not collide.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url
from sqlalchemy.exc import OperationalError

POSTGRES_ADMIN_URL = os.environ.get("SSTS_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/test")
KINDS = ("sqlite", "postgresql")
# For the tests whose cost is the engine's work (calibrations and trainings run as jobs): they
# run on PostgreSQL only. The rows they store are those every API test writes and reads on both
# back ends, and PostgreSQL is the stricter of the two (no NaN in JSON, no NUL in text).
POSTGRESQL_ONLY = pytest.mark.parametrize("database_url", ["postgresql"], indirect=True, scope="session")


@contextmanager
def fresh_database(kind: str, folder: Path) -> Iterator[str]:
    """The URL of a new empty database of `kind`, removed afterwards."""
    if kind == "sqlite":
        yield f"sqlite:///{folder / f'ssts-{secrets.token_hex(4)}.sqlite3'}"
        return
    with _fresh_postgres() as url:
        yield url


@contextmanager
def _fresh_postgres() -> Iterator[str]:
    admin = create_engine(POSTGRES_ADMIN_URL, isolation_level="AUTOCOMMIT", connect_args={"connect_timeout": 5})
    name = f"ssts_test_{os.getpid()}_{secrets.token_hex(4)}"
    try:
        with admin.connect() as connection:
            connection.execute(text(f'CREATE DATABASE "{name}"'))
    except OperationalError as exc:
        admin.dispose()
        message = f"PostgreSQL at {make_url(POSTGRES_ADMIN_URL).render_as_string()} is not reachable: {exc}"
        if os.environ.get("CI"):
            pytest.fail(message)  # CI has PostgreSQL: its absence is a failure there
        pytest.skip(message)
    try:
        yield make_url(POSTGRES_ADMIN_URL).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()

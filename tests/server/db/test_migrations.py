"""The migrations build exactly the models' schema, on SQLite and PostgreSQL, and start-up applies them."""

from collections.abc import Iterator
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import Column, Integer, MetaData, Table, inspect

from server.config import Settings
from server.db import migrate
from server.db.engine import make_engine
from server.db.metadata import metadata

from ..databases import KINDS, fresh_database
from ..testclient import TestClient


@pytest.fixture(params=KINDS)
def empty_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    with fresh_database(request.param, tmp_path) as url:
        yield url


def schema_diff(url: str, target: MetaData = metadata) -> list[object]:
    engine = make_engine(url)
    try:
        with engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            return list(compare_metadata(context, target))
    finally:
        engine.dispose()


def test_the_migrated_schema_is_the_models_schema(empty_url: str) -> None:
    migrate.upgrade(empty_url)
    assert schema_diff(empty_url) == []


def test_the_comparison_sees_a_difference(empty_url: str) -> None:
    migrate.upgrade(empty_url)
    extra = MetaData()
    for table in metadata.sorted_tables:
        table.to_metadata(extra)
    Table("not_migrated", extra, Column("id", Integer, primary_key=True))
    diff = schema_diff(empty_url, extra)
    assert [d[0] for d in diff if isinstance(d, tuple)] == ["add_table"]


def test_downgrade_removes_everything_and_upgrade_rebuilds_it(empty_url: str) -> None:
    migrate.upgrade(empty_url)
    migrate.downgrade(empty_url, "base")
    engine = make_engine(empty_url)
    try:
        assert set(inspect(engine).get_table_names()) == {"alembic_version"}
    finally:
        engine.dispose()
    migrate.upgrade(empty_url)
    assert schema_diff(empty_url) == []


def test_the_revision_file_is_dated() -> None:
    names = sorted(p.name for p in (migrate.MIGRATIONS_DIR / "versions").glob("*.py"))
    assert names[:2] == ["2026_12_14_0001_initial.py", "2026_12_14_0002_segmentation_encodings.py"]
    # Files sort by date and number, and the newest is the head.
    assert migrate.head_revision() == names[-1].split("_")[3]


def test_server_start_up_migrates(empty_url: str, tmp_path: Path) -> None:
    from server.app import create_app

    app = create_app(Settings(data_dir=tmp_path, database_url=empty_url))
    assert migrate.current_revision(app.state.runtime.engine) is None
    with TestClient(app) as client:
        assert client.get("/readyz").status_code == 200
        assert migrate.current_revision(app.state.runtime.engine) == migrate.head_revision()

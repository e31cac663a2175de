"""SQL shared by a surgery's versioned results (calibrations, trained models, segmentations).

Each result has an `id`, its `surgery_id`, a `version` (1, 2, ... per surgery; the highest is
the latest) and the `job_id` that made it (unique: a re-run of the job replaces its result).
A repository names its model, the rows loaded with it, and the stored files a row refers to.
"""

from __future__ import annotations

import datetime as dt
import uuid
from collections.abc import Sequence
from typing import Any, ClassVar, Generic, TypeVar

from sqlalchemy import ForeignKey, Integer, Select, func, select
from sqlalchemy.orm import Mapped, Session, mapped_column
from sqlalchemy.orm.interfaces import LoaderOption

from .base import Base, created_at, uuid_pk

Result = TypeVar("Result", bound=Base)


class VersionedColumns:
    """The columns of every versioned result table (a mixin of its model): its id, its surgery,
    the job that made it (unique: a re-run replaces it), its version and when it was made."""

    id: Mapped[uuid.UUID] = uuid_pk()
    surgery_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("surgeries.id", ondelete="CASCADE"), index=True)
    job_id: Mapped[uuid.UUID | None] = mapped_column(
        ForeignKey("jobs.id", ondelete="SET NULL"), default=None, unique=True
    )
    version: Mapped[int] = mapped_column(Integer)
    created_at: Mapped[dt.datetime] = created_at()


class VersionedResults(Generic[Result]):
    """get / latest / all / of_job / next_version / add / delete of one result table."""

    model: ClassVar[type[Any]]
    # What the API calls a result and the problem it answers for a missing one.
    noun: ClassVar[str]
    not_found: ClassVar[type[Exception]]
    # The rows a result is read with (its labels, its masks), e.g. selectinload(Model.children).
    eager: ClassVar[tuple[LoaderOption, ...]] = ()

    def __init__(self, session: Session) -> None:
        self.session = session

    def _query(self) -> Select[Any]:
        return select(self.model).options(*self.eager)

    def get(self, surgery_id: uuid.UUID, result_id: uuid.UUID) -> Result | None:
        """The surgery's result `result_id`, None if it has no such result."""
        return self.session.scalar(self._query().where(self.model.id == result_id, self.model.surgery_id == surgery_id))

    def require(self, surgery_id: uuid.UUID, result_id: uuid.UUID) -> Result:
        """`get`, or the package's not-found problem naming the surgery and the id."""
        found = self.get(surgery_id, result_id)
        if found is None:
            raise self.not_found(f"surgery {surgery_id} has no {self.noun} {result_id}")
        return found

    def latest(self, surgery_id: uuid.UUID) -> Result | None:
        return self.session.scalar(
            self._query().where(self.model.surgery_id == surgery_id).order_by(self.model.version.desc()).limit(1)
        )

    def all(self, surgery_id: uuid.UUID) -> Sequence[Result]:
        """Every version, newest first (without the rows loaded with one)."""
        return self.session.scalars(
            select(self.model).where(self.model.surgery_id == surgery_id).order_by(self.model.version.desc())
        ).all()

    def of_job(self, job_id: uuid.UUID) -> Result | None:
        return self.session.scalar(self._query().where(self.model.job_id == job_id))

    def next_version(self, surgery_id: uuid.UUID) -> int:
        top = self.session.scalar(select(func.max(self.model.version)).where(self.model.surgery_id == surgery_id))
        return (top or 0) + 1

    def add(self, result: Result, children: Sequence[Base] = ()) -> Result:
        """Insert the result, then the rows that belong to it (`attach` sets their key)."""
        self.session.add(result)
        self.session.flush()
        for child in children:
            self.attach(result, child)
            self.session.add(child)
        self.session.flush()
        return result

    def delete(self, result: Result) -> set[str]:
        """Delete the result and its rows; returns the storage keys they referred to."""
        keys = self.storage_keys(result)
        for child in self.children(result):
            self.session.delete(child)
        self.session.delete(result)
        self.session.flush()
        return keys

    def attach(self, result: Result, child: Base) -> None:
        """Make `child` one of `result`'s rows (set its foreign key)."""
        raise TypeError(f"{type(self).__name__} results have no rows of their own")

    def children(self, result: Result) -> Sequence[Base]:
        return ()

    def storage_keys(self, result: Result) -> set[str]:
        raise NotImplementedError

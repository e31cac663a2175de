"""What every job phase shares: its context from the runner, its inputs, its stored files and
the save of its result.

Each phase reads its inputs in its own session, runs the engine outside any transaction,
stores files, then saves its row in one short transaction that first checks the job is
still this worker's (`saving`). A re-run of a job replaces what an earlier run of the same
job saved (`job_id` is unique in each result table), so results are never duplicated. The
phases of each kind are in `kinds/`.
"""

from __future__ import annotations

import contextlib
import uuid
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any, TypedDict, TypeVar

from sqlalchemy import select
from sqlalchemy.orm import Session

from ssts_engine.errors import SstsError, VideoError

from ..db import references
from ..db.engine import on_rollback
from ..db.versioned import VersionedResults
from ..storage import Storage
from ..surgeries.models import Surgery, Upload

Progress = Callable[[float, str], None]


class PhaseContext:
    """What a phase needs from its runner: sessions, storage, settings, progress and the save check."""

    def __init__(
        self,
        *,
        job_id: uuid.UUID,
        surgery_id: uuid.UUID,
        storage: Storage,
        read: Callable[[], AbstractContextManager[Session]],
        save: Callable[[], AbstractContextManager[Session]],
        progress: Progress,
        device: str,
        calibration_workers: int,
    ) -> None:
        self.job_id = job_id
        self.surgery_id = surgery_id
        self.storage = storage
        self.read = read  # a context manager: a session to read inputs
        self.save = save  # a context manager: a session that commits, only while the job is this worker's
        self.progress = progress
        self.device = device
        self.calibration_workers = calibration_workers


class InputGone(SstsError):
    """An input the job was created with is no longer there (deleted meanwhile)."""


@contextlib.contextmanager
def stored_video(storage: Storage, key: str) -> Iterator[Path]:
    """The surgery's stored video as a local file. The engine's errors name the file by its path,
    which is the server's storage layout: they say "the surgery's stored video" instead."""
    with storage.local_path(key) as path:
        try:
            yield path
        except VideoError as exc:
            what = str(exc).replace(f"{path}: ", "").replace(str(path), "the video")
            raise VideoError(
                f"the surgery's stored video cannot be read ({what}); upload the video again, then run the job again"
            ) from exc


def surgery_inputs(session: Session, surgery_id: uuid.UUID) -> tuple[Surgery, Upload | None, Upload | None]:
    surgery = session.get(Surgery, surgery_id)
    if surgery is None:
        raise InputGone(f"surgery {surgery_id} was deleted")
    return surgery, surgery.upload("video"), surgery.upload("joints")


Present = TypeVar("Present")


def still_there(value: Present | None, gone: str) -> Present:
    """`value`, an input the job was created with; InputGone(`gone`) if it was removed meanwhile."""
    if value is None:
        raise InputGone(gone)
    return value


Repository = TypeVar("Repository", bound=VersionedResults[Any])


class ResultOwner(TypedDict):
    """The columns every saved result row carries: whose it is, which job made it, its version."""

    surgery_id: uuid.UUID
    job_id: uuid.UUID
    version: int


@contextlib.contextmanager
def saving(
    ctx: PhaseContext, repository: Callable[[Session], Repository], created: set[str]
) -> Iterator[tuple[Repository, ResultOwner]]:
    """Save a phase's result: a transaction that commits only while the job is this worker's,
    with the surgery's row held while the version is chosen. A re-run of the job replaces what
    an earlier run saved (its row deleted, its version kept); the files only the replaced row
    used are released once the new row is in, and the files this run `created` are deleted
    should the transaction roll back. Yields the repository and the new row's owner columns."""
    with ctx.save() as session:
        on_rollback(session, lambda: delete_unreferenced(ctx.storage, created))
        lock_surgery(session, ctx.surgery_id)
        repo = repository(session)
        old = repo.of_job(ctx.job_id)
        if old is None:
            version, old_keys = repo.next_version(ctx.surgery_id), set()
        else:
            version, old_keys = int(old.version), repo.delete(old)
        yield repo, ResultOwner(surgery_id=ctx.surgery_id, job_id=ctx.job_id, version=version)
        references.release(session, ctx.storage, old_keys)


def put(storage: Storage, data: bytes, created: set[str]) -> str:
    """Store `data`; its key joins `created` when this call created the file."""
    stored, new = storage.put_new(data)
    if new:
        created.add(stored.key)
    return stored.key


def delete_unreferenced(storage: Storage, keys: set[str]) -> None:
    for key in sorted(keys):
        storage.delete(key)


def lock_surgery(session: Session, surgery_id: uuid.UUID) -> None:
    """Hold the surgery's row while a version number is chosen (PostgreSQL; SQLite has one writer)."""
    if session.scalar(select(Surgery.id).where(Surgery.id == surgery_id).with_for_update()) is None:
        raise InputGone(f"surgery {surgery_id} was deleted")

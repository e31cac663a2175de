"""Which stored files the database refers to, so that a file is deleted only when nothing does.

Storage is content-addressed: two uploads of the same bytes (to two surgeries, or twice)
share one file. Every column that holds a storage key is listed here; a table that comes
later and stores files adds its column to `KEY_COLUMNS`.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterable

from sqlalchemy import select
from sqlalchemy.orm import InstrumentedAttribute, Session

from ..calibrations.models import Calibration, CalibrationLabel
from ..corrections.models import Correction
from ..segmentations.models import Segmentation, SegmentationMask
from ..storage import Storage, StoredObject
from ..surgeries.models import Upload
from ..trained_models.models import TrainedModel
from .engine import on_commit, on_rollback

KEY_COLUMNS: tuple[InstrumentedAttribute[str] | InstrumentedAttribute[str | None], ...] = (
    Upload.storage_key,
    Upload.timestamps_key,
    Calibration.trace_key,
    Calibration.overview_key,
    CalibrationLabel.storage_key,
    Correction.labels_key,
    TrainedModel.checkpoint_key,
    SegmentationMask.storage_key,
    Segmentation.encodings_key,
)
_BATCH = 500


def keys_of_surgery(session: Session, surgery_id: uuid.UUID) -> set[str]:
    """Every storage key that the surgery's rows refer to."""
    queries = [
        select(Upload.storage_key).where(Upload.surgery_id == surgery_id),
        select(Upload.timestamps_key).where(Upload.surgery_id == surgery_id),
        select(Calibration.trace_key).where(Calibration.surgery_id == surgery_id),
        select(Calibration.overview_key).where(Calibration.surgery_id == surgery_id),
        select(CalibrationLabel.storage_key).join(Calibration).where(Calibration.surgery_id == surgery_id),
        select(Correction.labels_key).where(Correction.surgery_id == surgery_id),
        select(TrainedModel.checkpoint_key).where(TrainedModel.surgery_id == surgery_id),
        select(SegmentationMask.storage_key).join(Segmentation).where(Segmentation.surgery_id == surgery_id),
        select(Segmentation.encodings_key).where(Segmentation.surgery_id == surgery_id),
    ]
    keys: set[str] = set()
    for query in queries:
        keys.update(k for k in session.scalars(query) if k)
    return keys


def referenced(session: Session, keys: Iterable[str]) -> set[str]:
    """The subset of `keys` that some row still refers to (as the session sees it, flushed)."""
    wanted = sorted(set(keys))
    found: set[str] = set()
    for start in range(0, len(wanted), _BATCH):
        batch = wanted[start : start + _BATCH]
        for column in KEY_COLUMNS:
            found.update(k for k in session.scalars(select(column).where(column.in_(batch)).distinct()) if k)
    return found


def store(session: Session, storage: Storage, data: bytes) -> StoredObject:
    """Store `data` for a row of this transaction: a file it created is deleted again if the
    transaction rolls back (one the storage already held stays)."""
    stored, created = storage.put_new(data)
    if created:
        on_rollback(session, lambda: storage.delete(stored.key))
    return stored


def release(session: Session, storage: Storage, keys: Iterable[str]) -> None:
    """Delete, once the transaction commits, those of `keys` that no row refers to any more."""
    session.flush()
    orphans = set(keys) - referenced(session, keys)
    if orphans:
        on_commit(session, lambda: _delete(storage, orphans))


def _delete(storage: Storage, keys: set[str]) -> None:
    for key in sorted(keys):
        storage.delete(key)

"""SQL for calibrations: versions per surgery, and the replace-by-job a re-run needs."""

from __future__ import annotations

import uuid
from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session, selectinload

from .models import Calibration, CalibrationLabel


class CalibrationRepository:
    def __init__(self, session: Session) -> None:
        self.session = session

    def get(self, surgery_id: uuid.UUID, calibration_id: uuid.UUID) -> Calibration | None:
        return self.session.scalar(
            select(Calibration)
            .options(selectinload(Calibration.labels))
            .where(Calibration.id == calibration_id, Calibration.surgery_id == surgery_id)
        )

    def latest(self, surgery_id: uuid.UUID) -> Calibration | None:
        return self.session.scalar(
            select(Calibration)
            .options(selectinload(Calibration.labels))
            .where(Calibration.surgery_id == surgery_id)
            .order_by(Calibration.version.desc())
            .limit(1)
        )

    def all(self, surgery_id: uuid.UUID) -> Sequence[Calibration]:
        return self.session.scalars(
            select(Calibration).where(Calibration.surgery_id == surgery_id).order_by(Calibration.version.desc())
        ).all()

    def of_job(self, job_id: uuid.UUID) -> Calibration | None:
        return self.session.scalar(
            select(Calibration).options(selectinload(Calibration.labels)).where(Calibration.job_id == job_id)
        )

    def next_version(self, surgery_id: uuid.UUID) -> int:
        top = self.session.scalar(select(func.max(Calibration.version)).where(Calibration.surgery_id == surgery_id))
        return (top or 0) + 1

    def add(self, calibration: Calibration, labels: dict[int, str]) -> Calibration:
        self.session.add(calibration)
        self.session.flush()
        for index, key in sorted(labels.items()):
            self.session.add(CalibrationLabel(calibration_id=calibration.id, frame_index=index, storage_key=key))
        self.session.flush()
        return calibration

    def delete(self, calibration: Calibration) -> set[str]:
        """Delete the calibration and its labels; returns the storage keys they referred to."""
        keys = {label.storage_key for label in calibration.labels}
        keys.update(k for k in (calibration.trace_key, calibration.overview_key) if k)
        for label in list(calibration.labels):
            self.session.delete(label)
        self.session.delete(calibration)
        self.session.flush()
        return keys

"""SQL for segmentations and their per-frame masks."""

from __future__ import annotations

import uuid
from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session, selectinload

from .models import Segmentation, SegmentationMask


class SegmentationRepository:
    def __init__(self, session: Session) -> None:
        self.session = session

    def all(self, surgery_id: uuid.UUID) -> Sequence[Segmentation]:
        return self.session.scalars(
            select(Segmentation).where(Segmentation.surgery_id == surgery_id).order_by(Segmentation.version.desc())
        ).all()

    def get(self, surgery_id: uuid.UUID, segmentation_id: uuid.UUID) -> Segmentation | None:
        return self.session.scalar(
            select(Segmentation)
            .options(selectinload(Segmentation.masks))
            .where(Segmentation.id == segmentation_id, Segmentation.surgery_id == surgery_id)
        )

    def find(self, surgery_id: uuid.UUID, segmentation_id: uuid.UUID | None) -> Segmentation | None:
        """The segmentation, or the surgery's newest when `segmentation_id` is None; its mask rows
        load only when read."""
        query = select(Segmentation).where(Segmentation.surgery_id == surgery_id)
        if segmentation_id is not None:
            return self.session.scalar(query.where(Segmentation.id == segmentation_id))
        return self.session.scalar(query.order_by(Segmentation.version.desc()).limit(1))

    def of_job(self, job_id: uuid.UUID) -> Segmentation | None:
        return self.session.scalar(
            select(Segmentation).options(selectinload(Segmentation.masks)).where(Segmentation.job_id == job_id)
        )

    def next_version(self, surgery_id: uuid.UUID) -> int:
        top = self.session.scalar(
            select(func.max(Segmentation.version)).where(Segmentation.surgery_id == surgery_id)
        )
        return (top or 0) + 1

    def add(self, segmentation: Segmentation, masks: list[SegmentationMask]) -> Segmentation:
        self.session.add(segmentation)
        self.session.flush()
        for mask in masks:
            mask.segmentation_id = segmentation.id
            self.session.add(mask)
        self.session.flush()
        return segmentation

    def delete(self, segmentation: Segmentation) -> set[str]:
        keys = {mask.storage_key for mask in segmentation.masks}
        if segmentation.encodings_key:
            keys.add(segmentation.encodings_key)
        for mask in list(segmentation.masks):
            self.session.delete(mask)
        self.session.delete(segmentation)
        self.session.flush()
        return keys

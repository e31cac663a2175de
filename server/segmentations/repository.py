"""SQL for segmentations: versions per surgery with their per-frame mask rows (server/db/versioned.py)."""

from __future__ import annotations

import uuid
from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import selectinload

from ..db.base import Base
from ..db.versioned import VersionedResults
from .errors import SegmentationNotFound
from .models import Segmentation, SegmentationMask


class SegmentationRepository(VersionedResults[Segmentation]):
    model = Segmentation
    noun = "segmentation"
    not_found = SegmentationNotFound
    eager = (selectinload(Segmentation.masks),)

    def find(self, surgery_id: uuid.UUID, segmentation_id: uuid.UUID | None) -> Segmentation | None:
        """The segmentation, or the surgery's newest when `segmentation_id` is None; its mask rows
        load only when read."""
        query = select(Segmentation).where(Segmentation.surgery_id == surgery_id)
        if segmentation_id is not None:
            return self.session.scalar(query.where(Segmentation.id == segmentation_id))
        return self.session.scalar(query.order_by(Segmentation.version.desc()).limit(1))

    def attach(self, result: Segmentation, child: Base) -> None:
        assert isinstance(child, SegmentationMask)
        child.segmentation_id = result.id

    def children(self, result: Segmentation) -> Sequence[Base]:
        return list(result.masks)

    def storage_keys(self, result: Segmentation) -> set[str]:
        keys = {mask.storage_key for mask in result.masks}
        if result.encodings_key:
            keys.add(result.encodings_key)
        return keys

"""The segmentations table and its per-frame masks."""

from __future__ import annotations

import uuid
from typing import Any

from sqlalchemy import JSON, CheckConstraint, Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from ..db.base import Base
from ..db.versioned import VersionedColumns


class Segmentation(VersionedColumns, Base):
    """One run of a model over frames of the surgery's video.

    `encoding` says what a mask PNG holds: `binary` (0/255, tool or not) or `arms` (0 for
    background, k for the surgery's k-th arm, 1-based).
    """

    __tablename__ = "segmentations"
    __table_args__ = (
        UniqueConstraint("surgery_id", "version"),
        CheckConstraint("encoding IN ('binary', 'arms')", name="encoding"),
    )

    model_id: Mapped[uuid.UUID | None] = mapped_column(
        ForeignKey("models.id", ondelete="SET NULL"), default=None, index=True
    )
    encoding: Mapped[str] = mapped_column(String(16), default="binary")
    params: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    frame_count: Mapped[int] = mapped_column(Integer, default=0)
    # The masks' export encodings (server/exports/store.py), written by the segment job, or by
    # the first export of a segmentation saved before they existed.
    encodings_key: Mapped[str | None] = mapped_column(String(80), default=None, index=True)

    masks: Mapped[list[SegmentationMask]] = relationship(
        back_populates="segmentation", passive_deletes=True, order_by="SegmentationMask.frame_index"
    )


class SegmentationMask(Base):
    """The stored mask PNG of one frame (0-based index); `score`, how sure the segmentation is of
    it (0 to 1; the Label Studio prediction's score, lowest first = most worth correcting);
    `doubt`, what that rests on (`FrameDoubt.to_dict()`: the network's uncertainty and its
    disagreement with the projection at T*), None for segmentations made before it was kept."""

    __tablename__ = "segmentation_masks"

    segmentation_id: Mapped[uuid.UUID] = mapped_column(
        ForeignKey("segmentations.id", ondelete="CASCADE"), primary_key=True
    )
    frame_index: Mapped[int] = mapped_column(Integer, primary_key=True)
    storage_key: Mapped[str] = mapped_column(String(80), index=True)
    score: Mapped[float | None] = mapped_column(Float, default=None)
    doubt: Mapped[dict[str, float] | None] = mapped_column(JSON, default=None)

    segmentation: Mapped[Segmentation] = relationship(back_populates="masks")

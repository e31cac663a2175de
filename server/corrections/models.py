"""The corrections table: label maps a labeller drew or fixed, per frame, versioned."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Any

from sqlalchemy import JSON, Boolean, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from ..db.base import Base, created_at, uuid_pk


class Correction(Base):
    """One frame's corrected label map (`labels_key`: an index PNG on the uploaded frames'
    grid, 0 background, i + 1 arm i), version 1, 2, ... per frame; the highest is the one in use.

    `source` says where it came from (`coco upload`, `labelstudio webhook: project 3, task 17`);
    `arms` holds, per arm in the surgery's order, `{"name", "pixels", "flag"}`: `flag` is why
    the arm's mask is doubtful (empty where the projection at T* shows the arm), else None;
    `flagged` is true when any arm has a flag.
    """

    __tablename__ = "corrections"
    __table_args__ = (UniqueConstraint("surgery_id", "frame_index", "version"),)

    id: Mapped[uuid.UUID] = uuid_pk()
    surgery_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("surgeries.id", ondelete="CASCADE"), index=True)
    frame_index: Mapped[int] = mapped_column(Integer)
    version: Mapped[int] = mapped_column(Integer)
    source: Mapped[str] = mapped_column(String(200))
    labels_key: Mapped[str] = mapped_column(String(80), index=True)
    arms: Mapped[list[dict[str, Any]]] = mapped_column(JSON)
    flagged: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[dt.datetime] = created_at()

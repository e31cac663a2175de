"""A surgery and its uploaded inputs."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Any

from sqlalchemy import JSON, BigInteger, CheckConstraint, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from ..db.base import Base, created_at, uuid_pk

UPLOAD_KINDS = ("video", "joints")


class Surgery(Base):
    """`description` is the surgery description JSON as the user posted it (docs/surgery-format.md).

    `auto_retrain_after`: after this many new corrections, a `retrain` job is queued (None: never);
    `corrections_pending` counts the corrections stored since the last one was queued."""

    __tablename__ = "surgeries"

    id: Mapped[uuid.UUID] = uuid_pk()
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(200))
    description: Mapped[dict[str, Any]] = mapped_column(JSON)
    created_at: Mapped[dt.datetime] = created_at()
    auto_retrain_after: Mapped[int | None] = mapped_column(Integer, default=None)
    corrections_pending: Mapped[int] = mapped_column(Integer, default=0, server_default="0")

    uploads: Mapped[list[Upload]] = relationship(
        back_populates="surgery", passive_deletes=True, order_by="Upload.kind"
    )

    def upload(self, kind: str) -> Upload | None:
        return next((u for u in self.uploads if u.kind == kind), None)


class Upload(Base):
    """The current video or joint log of a surgery (one of each; a new upload replaces it).

    `info` holds what validation found: for a video `frame_count`, `fps`, `width`, `height`,
    `first_time_s`, `last_time_s` (the per-frame timestamps are the stored file
    `timestamps_key`: little-endian float64 seconds), `source` ("video", or "frame-archive"
    for a zip or tar of frames stored as a lossless video) and `archive` (what the archive
    held, or null; rows from before these two have neither); for a joint log `clock`,
    `rows`, `first`, `last` (clock values) and `columns`.
    """

    __tablename__ = "uploads"
    __table_args__ = (
        UniqueConstraint("surgery_id", "kind"),
        CheckConstraint("kind IN ('video', 'joints')", name="kind"),
    )

    id: Mapped[uuid.UUID] = uuid_pk()
    surgery_id: Mapped[uuid.UUID] = mapped_column(ForeignKey("surgeries.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(16))
    storage_key: Mapped[str] = mapped_column(String(80), index=True)
    size_bytes: Mapped[int] = mapped_column(BigInteger)
    sha256: Mapped[str] = mapped_column(String(64))
    filename: Mapped[str | None] = mapped_column(String(255), default=None)
    content_type: Mapped[str | None] = mapped_column(String(200), default=None)
    info: Mapped[dict[str, Any]] = mapped_column(JSON)
    timestamps_key: Mapped[str | None] = mapped_column(String(80), default=None, index=True)
    created_at: Mapped[dt.datetime] = created_at()

    surgery: Mapped[Surgery] = relationship(back_populates="uploads")

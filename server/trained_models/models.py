"""The models table: a trained network's checkpoint, where it came from, and its figures."""

from __future__ import annotations

import uuid
from typing import Any

from sqlalchemy import JSON, BigInteger, ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from ..db.base import Base
from ..db.versioned import VersionedColumns


class TrainedModel(VersionedColumns, Base):
    """`checkpoint_key` is the stored checkpoint (`checkpoint_to_bytes`); `metrics` the training
    figures (loss per epoch, time, ...); `config` the training settings (profile, seed, ...)."""

    __tablename__ = "models"
    __table_args__ = (UniqueConstraint("surgery_id", "version"),)

    calibration_id: Mapped[uuid.UUID | None] = mapped_column(
        ForeignKey("calibrations.id", ondelete="SET NULL"), default=None, index=True
    )
    checkpoint_key: Mapped[str] = mapped_column(String(80), index=True)
    checkpoint_bytes: Mapped[int] = mapped_column(BigInteger)
    config: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    metrics: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)

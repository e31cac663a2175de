"""The calibrations table and the label masks a calibration drew."""

from __future__ import annotations

import uuid
from typing import Any

from sqlalchemy import JSON, Float, ForeignKey, Integer, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column, relationship

from ..db.base import Base
from ..db.versioned import VersionedColumns


class Calibration(VersionedColumns, Base):
    """T* (`T_cam_robot`, 4x4 row-major mm) found from `frames`; earlier versions stay.

    `trace_key` is the stored search trace (JSON); `config` the calibration settings used;
    `job_id` the job that made it (a re-run of the job replaces its calibration). `quality` is
    the engine's verdict on T* (`CalibrationQuality.to_dict()`) and `overview_key` its stored
    contact sheet (PNG); both None for calibrations saved before verdicts were kept.
    `field_of_view` is the camera's field of view the calibration used
    (`FieldOfView.to_dict()`: the description's, or the one the frames showed); None when the
    whole frame shows the scene. Training and segmentation keep to it.
    """

    __tablename__ = "calibrations"
    __table_args__ = (UniqueConstraint("surgery_id", "version"),)

    T_cam_robot: Mapped[list[list[float]]] = mapped_column(JSON)
    score: Mapped[float] = mapped_column(Float)
    method: Mapped[str] = mapped_column(String(32))
    frames: Mapped[list[int]] = mapped_column(JSON)
    trace_key: Mapped[str | None] = mapped_column(String(80), default=None, index=True)
    config: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    elapsed_s: Mapped[float | None] = mapped_column(Float, default=None)
    quality: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)
    overview_key: Mapped[str | None] = mapped_column(String(80), default=None, index=True)
    field_of_view: Mapped[dict[str, Any] | None] = mapped_column(JSON, default=None)

    labels: Mapped[list[CalibrationLabel]] = relationship(
        back_populates="calibration", passive_deletes=True, order_by="CalibrationLabel.frame_index"
    )


class CalibrationLabel(Base):
    """The 0/255 PNG label mask the calibration drew for one frame (0-based index)."""

    __tablename__ = "calibration_labels"

    calibration_id: Mapped[uuid.UUID] = mapped_column(
        ForeignKey("calibrations.id", ondelete="CASCADE"), primary_key=True
    )
    frame_index: Mapped[int] = mapped_column(Integer, primary_key=True)
    storage_key: Mapped[str] = mapped_column(String(80), index=True)

    calibration: Mapped[Calibration] = relationship(back_populates="labels")

"""SQL of the corrections table: the newest version of each frame's, and every version."""

from __future__ import annotations

import uuid
from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from .models import Correction


class CorrectionRepository:
    def __init__(self, session: Session) -> None:
        self.session = session

    def current(self, surgery_id: uuid.UUID) -> Sequence[Correction]:
        """The newest version of each corrected frame, in frame order."""
        newest = (
            select(Correction.frame_index, func.max(Correction.version).label("version"))
            .where(Correction.surgery_id == surgery_id)
            .group_by(Correction.frame_index)
            .subquery()
        )
        return self.session.scalars(
            select(Correction)
            .join(newest, (Correction.frame_index == newest.c.frame_index) & (Correction.version == newest.c.version))
            .where(Correction.surgery_id == surgery_id)
            .order_by(Correction.frame_index)
        ).all()

    def of_frame(self, surgery_id: uuid.UUID, frame: int) -> Sequence[Correction]:
        """Every version of one frame's correction, newest first."""
        return self.session.scalars(
            select(Correction)
            .where(Correction.surgery_id == surgery_id, Correction.frame_index == frame)
            .order_by(Correction.version.desc())
        ).all()

    def next_versions(self, surgery_id: uuid.UUID, frames: Sequence[int]) -> dict[int, int]:
        """The version a new correction of each of `frames` gets."""
        top: dict[int, int] = {
            frame: version
            for frame, version in self.session.execute(
                select(Correction.frame_index, func.max(Correction.version))
                .where(Correction.surgery_id == surgery_id, Correction.frame_index.in_(list(frames)))
                .group_by(Correction.frame_index)
            )
        }
        return {frame: (top.get(frame) or 0) + 1 for frame in frames}

    def add_all(self, corrections: Sequence[Correction]) -> None:
        self.session.add_all(corrections)
        self.session.flush()

    def delete_frame(self, surgery_id: uuid.UUID, frame: int) -> set[str]:
        """Delete every version of one frame's correction; returns the storage keys they held."""
        rows = self.of_frame(surgery_id, frame)
        keys = {row.labels_key for row in rows}
        for row in rows:
            self.session.delete(row)
        self.session.flush()
        return keys

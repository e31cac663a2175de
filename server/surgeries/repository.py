"""SQL for surgeries and uploads, always within one organisation."""

from __future__ import annotations

import uuid
from collections.abc import Sequence

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session, selectinload

from .models import Surgery, Upload


class SurgeryRepository:
    def __init__(self, session: Session) -> None:
        self.session = session

    def get(self, organisation_id: int, surgery_id: uuid.UUID, *, lock: bool = False) -> Surgery | None:
        """The surgery; `lock` holds its row until the transaction ends (PostgreSQL; SQLite has one writer)."""
        query = (
            select(Surgery)
            .options(selectinload(Surgery.uploads))
            .where(Surgery.id == surgery_id, Surgery.organisation_id == organisation_id)
        )
        if lock:
            query = query.with_for_update(of=Surgery)
        return self.session.scalar(query)

    def page(self, organisation_id: int, limit: int, offset: int) -> Sequence[Surgery]:
        return self.session.scalars(
            select(Surgery)
            .options(selectinload(Surgery.uploads))
            .where(Surgery.organisation_id == organisation_id)
            .order_by(Surgery.created_at.desc(), Surgery.id)
            .limit(limit)
            .offset(offset)
        ).all()

    def count(self, organisation_id: int) -> int:
        return self.session.scalar(
            select(func.count()).select_from(Surgery).where(Surgery.organisation_id == organisation_id)
        ) or 0

    def add(self, surgery: Surgery) -> Surgery:
        self.session.add(surgery)
        self.session.flush()
        return surgery

    def delete(self, surgery_id: uuid.UUID) -> None:
        """Delete the surgery; its uploads, jobs and results go with it (ON DELETE CASCADE)."""
        self.session.execute(delete(Surgery).where(Surgery.id == surgery_id))

    def replace_upload(self, surgery: Surgery, upload: Upload) -> Upload | None:
        """Make `upload` the surgery's upload of its kind; returns the one it replaced."""
        old = surgery.upload(upload.kind)
        if old is not None:
            surgery.uploads.remove(old)
            self.session.delete(old)
            # Delete before insert: (surgery_id, kind) is unique.
            self.session.flush()
        upload.surgery = surgery
        self.session.add(upload)
        self.session.flush()
        return old

    def delete_upload(self, surgery: Surgery, kind: str) -> Upload | None:
        old = surgery.upload(kind)
        if old is not None:
            surgery.uploads.remove(old)
            self.session.delete(old)
            self.session.flush()
        return old

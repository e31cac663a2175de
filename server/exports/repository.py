"""SQL of the exports: what one export request needs to know, read in one query.

Labelling tools fetch exports many at once, and the ORM's token, organisation, surgery,
uploads and segmentation loads cost more than building the (cached) body. One row answers
them all: the token and its organisation, the surgery if that organisation owns it, the
segmentation asked for (or the newest), and the video's frame count.
"""

from __future__ import annotations

import datetime as dt
import uuid
from dataclasses import dataclass
from typing import Any

from sqlalchemy import Connection, Select, and_, bindparam, select

from ..auth.models import ApiToken, Organisation
from ..segmentations.models import Segmentation
from ..surgeries.models import Surgery, Upload


@dataclass(frozen=True)
class ExportSource:
    """The row of an export request. The surgery's and segmentation's fields are None when the
    token's organisation has no such surgery, or the surgery no such segmentation."""

    token_prefix: str
    token_revoked_at: dt.datetime | None
    organisation_id: int
    organisation_name: str
    surgery_id: uuid.UUID | None
    segmentation_id: uuid.UUID | None
    video_info: dict[str, Any] | None


_SourceRow = Select[str, dt.datetime | None, int, str, uuid.UUID, uuid.UUID, dict[str, Any]]


def _source_query(by_id: bool) -> _SourceRow:
    """The export's row: by the segmentation's id, or the surgery's newest. Built once: building
    a statement costs the ORM more than SQLite takes to run it."""
    if by_id:
        segmentation_on = and_(
            Segmentation.id == bindparam("segmentation_id", type_=Segmentation.id.type),
            Segmentation.surgery_id == Surgery.id,
        )
    else:
        newest = (
            select(Segmentation.id)
            .where(Segmentation.surgery_id == Surgery.id)
            .order_by(Segmentation.version.desc())
            .limit(1)
            .correlate(Surgery)
            .scalar_subquery()
        )
        segmentation_on = Segmentation.id == newest
    surgery_on = and_(
        Surgery.id == bindparam("surgery_id", type_=Surgery.id.type), Surgery.organisation_id == Organisation.id
    )
    return (
        select(
            ApiToken.prefix, ApiToken.revoked_at, Organisation.id, Organisation.name, Surgery.id,
            Segmentation.id, Upload.info,
        )
        .join(Organisation, Organisation.id == ApiToken.organisation_id)
        .outerjoin(Surgery, surgery_on)
        .outerjoin(Segmentation, segmentation_on)
        .outerjoin(Upload, and_(Upload.surgery_id == Surgery.id, Upload.kind == "video"))
        .where(ApiToken.token_hash == bindparam("token_hash"))
    )


_BY_ID = _source_query(by_id=True)
_NEWEST = _source_query(by_id=False)


class ExportRepository:
    """On a plain connection: the lookup makes no ORM objects, and an ORM session's own
    bookkeeping would cost more than the query."""

    def __init__(self, connection: Connection) -> None:
        self.connection = connection

    def source(
        self, token_hash: str, surgery_id: uuid.UUID, segmentation_id: uuid.UUID | None
    ) -> ExportSource | None:
        """The export's row for this token, or None for a token that is not known."""
        params: dict[str, Any] = {"token_hash": token_hash, "surgery_id": surgery_id}
        if segmentation_id is not None:
            params["segmentation_id"] = segmentation_id
        row = self.connection.execute(_NEWEST if segmentation_id is None else _BY_ID, params).first()
        return None if row is None else ExportSource(*row)

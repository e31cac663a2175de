"""What the ML backend remembers of each Label Studio project connected to it."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Any

from sqlalchemy import JSON, ForeignKey, String, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from ..db.base import Base, utcnow


class LabelStudioProject(Base):
    """A Label Studio project that called `/labelstudio/setup` or `/predict` with an organisation's token.

    Label Studio sends a connection's `extra_params` to `/setup` only, never to `/predict`, so they
    are kept here (`params`), by the project's uid (`{project id}.{created timestamp}`).
    `surgery_id` is the surgery of `params`; `seen_surgery_id` the one the project's tasks named
    last, which `/setup` answers the model version of when `params` name none.
    """

    __tablename__ = "labelstudio_projects"
    __table_args__ = (UniqueConstraint("organisation_id", "project"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    organisation_id: Mapped[int] = mapped_column(ForeignKey("organisations.id", ondelete="CASCADE"), index=True)
    project: Mapped[str] = mapped_column(String(100))
    params: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)
    surgery_id: Mapped[uuid.UUID | None] = mapped_column(
        ForeignKey("surgeries.id", ondelete="SET NULL"), default=None, index=True
    )
    seen_surgery_id: Mapped[uuid.UUID | None] = mapped_column(
        ForeignKey("surgeries.id", ondelete="SET NULL"), default=None, index=True
    )
    updated_at: Mapped[dt.datetime] = mapped_column(default=utcnow, onupdate=utcnow)

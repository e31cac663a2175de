"""The API shapes of segmentations."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Any

from pydantic import BaseModel, Field

from .models import Segmentation


class SegmentationOut(BaseModel):
    id: uuid.UUID
    version: int
    job_id: uuid.UUID | None
    model_id: uuid.UUID | None
    encoding: str = Field(
        description="arms: each mask PNG holds 0 (background) or i + 1 (the surgery's arm i); "
        "binary (segmentations saved before arms were told apart): 0 background, 255 tool."
    )
    params: dict[str, Any]
    frame_count: int = Field(description="Frames segmented.")
    created_at: dt.datetime

    @classmethod
    def of(cls, s: Segmentation) -> SegmentationOut:
        return cls(
            id=s.id, version=s.version, job_id=s.job_id, model_id=s.model_id, encoding=s.encoding,
            params=s.params, frame_count=s.frame_count, created_at=s.created_at,
        )


class SegmentationList(BaseModel):
    items: list[SegmentationOut] = Field(description="Newest first.")

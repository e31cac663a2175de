"""The API shapes of trained models."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Any

from pydantic import BaseModel, Field

from .models import TrainedModel


class ModelOut(BaseModel):
    id: uuid.UUID
    version: int = Field(description="1, 2, ... per surgery; the highest is the latest.")
    job_id: uuid.UUID | None
    calibration_id: uuid.UUID | None = Field(description="The calibration whose labels it was trained on.")
    checkpoint_bytes: int
    config: dict[str, Any] = Field(description="The training settings (profile, epochs, seed, ...).")
    metrics: dict[str, Any] = Field(description="Training figures: loss per epoch, kept epoch, held-out IoU, time.")
    created_at: dt.datetime

    @classmethod
    def of(cls, m: TrainedModel) -> ModelOut:
        return cls(
            id=m.id, version=m.version, job_id=m.job_id, calibration_id=m.calibration_id,
            checkpoint_bytes=m.checkpoint_bytes, config=m.config, metrics=m.metrics, created_at=m.created_at,
        )


class ModelList(BaseModel):
    items: list[ModelOut] = Field(description="Every version, newest first.")

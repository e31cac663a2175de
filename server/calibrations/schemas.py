"""The API shapes of calibrations."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Any, Literal

from pydantic import BaseModel, Field

from .models import Calibration


class CalibrationQualityOut(BaseModel):
    verdict: Literal["ok", "doubtful", "failed"] = Field(
        description="ok: nothing label-free speaks against T*; doubtful: look at the contact sheet before "
        "training; failed: T* lies beside the tool (a pipeline stops before training)."
    )
    reasons: list[str] = Field(description="What the verdict rests on, in sentences; empty when ok.")
    checks: dict[str, float] = Field(description="The figures it rests on (docs/calibration.md).")
    frames: dict[str, dict[str, float]] = Field(
        default_factory=dict, description="Per-frame figures, keyed by the 0-based frame index."
    )


class FieldOfViewOut(BaseModel):
    shape: Literal["circle", "polygon"]
    centre_px: list[float] | None = Field(default=None, description="circle: its centre [x, y], raw pixels.")
    radius_px: float | None = Field(default=None, description="circle: its radius, raw pixels.")
    points_px: list[list[float]] | None = Field(
        default=None, description="polygon: its corners [[x, y], ...] in order, raw pixels."
    )
    source: Literal["given", "detected"] = Field(
        description="given: camera.field_of_view of the surgery description; detected: the calibration "
        "frames showed it (pixels that stay dark in every frame)."
    )


class CalibrationOut(BaseModel):
    id: uuid.UUID
    version: int = Field(description="1, 2, ... per surgery; the highest is the latest.")
    job_id: uuid.UUID | None
    T_cam_robot: list[list[float]] = Field(description="T*: robot frame to camera frame, 4x4 row-major, mm.")
    score: float
    method: str
    frames: list[int] = Field(description="The 0-based frames it was found from (and drew labels for).")
    config: dict[str, Any]
    elapsed_s: float | None
    quality: CalibrationQualityOut | None = Field(
        description="The verdict on T* from label-free evidence; its contact sheet is "
        "GET .../calibrations/{id}/overview.png. Null for calibrations saved before verdicts were kept."
    )
    field_of_view: FieldOfViewOut | None = Field(
        default=None,
        description="The part of the raw frame that shows the scene, as the calibration used it; its labels, "
        "and the masks of models trained on them, lie inside it. Null: the whole frame.",
    )
    created_at: dt.datetime

    @classmethod
    def of(cls, c: Calibration) -> CalibrationOut:
        return cls(
            id=c.id, version=c.version, job_id=c.job_id, T_cam_robot=c.T_cam_robot, score=c.score,
            method=c.method, frames=c.frames, config=c.config, elapsed_s=c.elapsed_s,
            quality=CalibrationQualityOut.model_validate(c.quality) if c.quality is not None else None,
            field_of_view=FieldOfViewOut.model_validate(c.field_of_view) if c.field_of_view is not None else None,
            created_at=c.created_at,
        )


class CalibrationList(BaseModel):
    latest: CalibrationOut | None = Field(description="The highest version, or null before any calibration.")
    items: list[CalibrationOut] = Field(description="Every version, newest first.")

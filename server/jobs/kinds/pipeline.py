"""`pipeline`: calibrate, train on its labels, segment with the model, in one job."""

from __future__ import annotations

import uuid
from typing import Any, Literal

from pydantic import Field, field_validator
from sqlalchemy.orm import Session

from ...surgeries.models import Surgery
from ..params import JobParams, check_job_frames
from ..phases import PhaseContext
from . import calibrate, segment, train
from .base import JobKind, Phase, require_uploads
from .calibrate import CalibrateParams
from .segment import SegmentParams, segments_with_its_own_model
from .train import TrainParams


class PipelineParams(JobParams):
    calibrate: CalibrateParams = Field(default_factory=CalibrateParams)
    train: TrainParams = Field(default_factory=TrainParams)
    segment: SegmentParams = Field(default_factory=SegmentParams)
    on_failed_calibration: Literal["stop", "continue"] = Field(
        default="stop",
        description="A calibration judged failed (quality.verdict): stop before training with its reasons "
        "as the job's error, or train on its labels anyway.",
    )

    @field_validator("train")
    @classmethod
    def _no_calibration_id(cls, value: TrainParams) -> TrainParams:
        if value.calibration_id is not None:
            raise ValueError("a pipeline trains on its own calibration: leave calibration_id out")
        return value

    _segment = field_validator("segment")(segments_with_its_own_model)


def check(session: Session, surgery: Surgery, params: PipelineParams) -> None:
    frame_count = require_uploads(surgery, joints=True)
    check_job_frames(params.calibrate.frames, frame_count, "calibrate.frames")
    check_job_frames(params.segment.frames, frame_count, "segment.frames")


def _calibrate(ctx: PhaseContext, params: PipelineParams, result: dict[str, Any]) -> None:
    saved = calibrate.record(ctx, params.calibrate, result)
    if params.on_failed_calibration == "stop":
        calibrate.check_calibration_for_training(ctx.surgery_id, saved)


def _train(ctx: PhaseContext, params: PipelineParams, result: dict[str, Any]) -> None:
    train.record(ctx, params.train, result, uuid.UUID(result["calibration_id"]))


def _segment(ctx: PhaseContext, params: PipelineParams, result: dict[str, Any]) -> None:
    segment.record(ctx, params.segment, result, uuid.UUID(result["model_id"]))


KIND = JobKind(
    "pipeline", PipelineParams, check,
    (Phase("calibrate", _calibrate), Phase("train", _train), Phase("segment", _segment)),
)

"""`retrain`: train on the latest calibration's labels with every correction, then segment with
the new model; what a surgery's `auto_retrain_after` queues."""

from __future__ import annotations

import uuid
from typing import Any

from pydantic import Field, field_validator
from sqlalchemy.orm import Session

from ...calibrations.repository import CalibrationRepository
from ...surgeries.models import Surgery
from ..params import JobParams, check_job_frames
from ..phases import PhaseContext
from . import segment, train
from .base import JobKind, Phase, named_or_latest, require_uploads
from .segment import SegmentParams, segments_with_its_own_model
from .train import TrainParams


class RetrainParams(JobParams):
    train: TrainParams = Field(default_factory=TrainParams)
    segment: SegmentParams = Field(default_factory=SegmentParams)

    _segment = field_validator("segment")(segments_with_its_own_model)


def check(session: Session, surgery: Surgery, params: RetrainParams) -> None:
    check_job_frames(params.segment.frames, require_uploads(surgery, joints=False), "segment.frames")
    params.train.calibration_id = named_or_latest(
        CalibrationRepository(session), surgery.id, params.train.calibration_id,
        "retraining needs a calibration's labels and the surgery has none: run a calibrate or pipeline job "
        f"first (POST /v1/surgeries/{surgery.id}/jobs)",
    ).id


def _train(ctx: PhaseContext, params: RetrainParams, result: dict[str, Any]) -> None:
    assert params.train.calibration_id is not None  # `check` filled it in
    train.record(ctx, params.train, result, params.train.calibration_id)


def _segment(ctx: PhaseContext, params: RetrainParams, result: dict[str, Any]) -> None:
    segment.record(ctx, params.segment, result, uuid.UUID(result["model_id"]))


KIND = JobKind("retrain", RetrainParams, check, (Phase("train", _train), Phase("segment", _segment)))

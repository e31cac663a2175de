"""What the corrections routes answer."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Any

from pydantic import BaseModel, Field

from .models import Correction


class ArmCorrectionOut(BaseModel):
    name: str = Field(description="The arm, as the surgery description names it.")
    pixels: int = Field(description="Pixels the labeller gave this arm (0: not visible in the frame).")
    flag: str | None = Field(
        description="Why this arm's mask is doubtful (left empty where the projection at T* shows the arm); "
        "null when it is not."
    )


class CorrectionOut(BaseModel):
    frame: int = Field(description="0-based frame index.")
    version: int = Field(description="1, 2, ... per frame; the newest is the one calibration and training use.")
    source: str = Field(description="Where it came from: the format uploaded, or the Label Studio task and project.")
    created_at: dt.datetime
    arms: list[ArmCorrectionOut]
    flagged: bool = Field(description="True when an arm carries a flag.")
    mask_url: str = Field(description="The label map PNG: 0 background, i + 1 the surgery's arm i.")

    @classmethod
    def of(cls, row: Correction) -> CorrectionOut:
        return cls(
            frame=row.frame_index,
            version=row.version,
            source=row.source,
            created_at=row.created_at,
            arms=[ArmCorrectionOut(**arm) for arm in row.arms],
            flagged=row.flagged,
            mask_url=f"/v1/surgeries/{row.surgery_id}/corrections/{row.frame_index}/mask.png",
        )


class CorrectionList(BaseModel):
    items: list[CorrectionOut] = Field(description="The newest correction of each corrected frame, in frame order.")


class CorrectionsStored(BaseModel):
    stored: list[CorrectionOut] = Field(description="Every frame the file corrected, as stored.")
    flagged: list[CorrectionOut] = Field(description="Those of `stored` with a doubtful arm (accepted).")
    retrain_job_id: uuid.UUID | None = Field(
        description="The retrain job these corrections queued (the surgery's auto_retrain_after), or null."
    )


class SuggestedFrameOut(BaseModel):
    frame: int = Field(description="0-based frame index.")
    usefulness: float = Field(description="0 to 1: how much correcting this frame is expected to help.")
    reason: str = Field(
        description="Why this frame: where the network and the projection disagree, or where it is unsure."
    )


class SuggestedFrames(BaseModel):
    segmentation_id: uuid.UUID = Field(description="The segmentation the suggestions are read from (the latest).")
    items: list[SuggestedFrameOut] = Field(
        description="Most useful first, spread over the video; corrected frames left out."
    )


def suggestion_out(item: Any) -> SuggestedFrameOut:
    return SuggestedFrameOut(frame=item.frame, usefulness=round(float(item.usefulness), 4), reason=item.reason)

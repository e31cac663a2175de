"""The API shapes of surgeries and uploads (separate from the ORM models)."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, StrictInt

from .models import Surgery, Upload


class FrameArchiveInfo(BaseModel):
    """The zip or tar of frames a video was made of. Frame i is its i-th image in order of the
    number in its name (gaps in the numbering are closed up)."""

    format: Literal["zip", "tar", "tar.gz"]
    size_bytes: int = Field(description="The archive's size as uploaded (the upload's size_bytes is the video's).")
    skipped: int = Field(description="Folders and junk entries skipped (__MACOSX/, dot files, Thumbs.db).")
    first_name: str = Field(description="The member name of frame 0.")
    last_name: str = Field(description="The member name of the last frame.")
    first_number: int = Field(description="The number in frame 0's name.")
    last_number: int = Field(description="The number in the last frame's name.")
    missing_numbers: int = Field(
        description="Numbers between first_number and last_number that no frame has; 0: frame i is number "
        "first_number + i."
    )


class VideoInfo(BaseModel):
    frame_count: int = Field(description="Decoded frames; frames are numbered 0 to frame_count - 1.")
    fps: float = Field(description="The container's average frame rate (display only: frames have timestamps).")
    width: int
    height: int
    first_time_s: float = Field(description="Timestamp of frame 0, seconds from the stream's start.")
    last_time_s: float = Field(description="Timestamp of the last frame.")
    source: Literal["video", "frame-archive"] = Field(
        default="video", description="What was uploaded: a video, or a zip or tar of frames made a lossless video."
    )
    archive: FrameArchiveInfo | None = Field(default=None, description="The frame archive, if the source is one.")


class JointLogInfo(BaseModel):
    clock: Literal["time_s", "frame"] = Field(description="The log's clock column.")
    rows: int
    first: float = Field(description="First clock value (seconds, or 0-based frame index).")
    last: float = Field(description="Last clock value.")
    columns: list[str] = Field(description="The joint columns the surgery's arms read.")


class _UploadBase(BaseModel):
    id: uuid.UUID
    size_bytes: int
    sha256: str = Field(description="SHA-256 of the uploaded bytes, hex.")
    filename: str | None = Field(description="The file name the client sent, if any (informational).")
    content_type: str | None
    created_at: dt.datetime

    @classmethod
    def of(cls, upload: Upload) -> Self:
        """The upload's row; its `info` is read by the subclass's own model of it."""
        return cls.model_validate({**_upload_fields(upload), "info": upload.info})


class VideoUpload(_UploadBase):
    kind: Literal["video"] = "video"
    info: VideoInfo


class JointLogUpload(_UploadBase):
    kind: Literal["joints"] = "joints"
    info: JointLogInfo


class SurgeryCreated(BaseModel):
    id: uuid.UUID
    name: str
    created_at: dt.datetime


class SurgeryOut(BaseModel):
    id: uuid.UUID
    name: str = Field(description="The description's `name`.")
    description: dict[str, Any] = Field(description="The surgery description as posted (docs/surgery-format.md).")
    created_at: dt.datetime
    video: VideoUpload | None = Field(description="The uploaded video, or null.")
    joints: JointLogUpload | None = Field(description="The uploaded joint log, or null.")
    auto_retrain_after: int | None = Field(
        description="After this many new corrections a retrain job (train, then segment) is queued; null: never."
    )
    corrections_pending: int = Field(description="Corrections stored since the last retrain job was queued.")

    @classmethod
    def of(cls, surgery: Surgery) -> SurgeryOut:
        video, joints = surgery.upload("video"), surgery.upload("joints")
        return cls(
            id=surgery.id,
            name=surgery.name,
            description=surgery.description,
            created_at=surgery.created_at,
            video=VideoUpload.of(video) if video else None,
            joints=JointLogUpload.of(joints) if joints else None,
            auto_retrain_after=surgery.auto_retrain_after,
            corrections_pending=surgery.corrections_pending or 0,
        )


class SurgerySettings(BaseModel):
    """The settings of a surgery that may change after it is created (only the fields given change)."""

    model_config = ConfigDict(extra="forbid")

    auto_retrain_after: StrictInt | None = Field(
        default=None, ge=1, le=100_000,
        description="Queue a retrain job (train on the latest calibration with every correction, then segment) "
        "after this many new corrections; null switches it off.",
    )


class SurgeryPage(BaseModel):
    items: list[SurgeryOut] = Field(description="Newest first.")
    total: int = Field(description="Surgeries of the organisation in all pages.")
    limit: int
    offset: int


def _upload_fields(upload: Upload) -> dict[str, Any]:
    return {
        "id": upload.id,
        "size_bytes": upload.size_bytes,
        "sha256": upload.sha256,
        "filename": upload.filename,
        "content_type": upload.content_type,
        "created_at": upload.created_at,
    }

"""The client's own response models: small frozen dataclasses read from the service's JSON.

Each keeps the JSON it was read from as `raw` (what `ssts-client --json` prints), so a member
that the service adds later is never lost. Ids are strings (UUIDs); times are aware datetimes.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass, field
from typing import Any


def _time(value: Any) -> dt.datetime | None:
    return dt.datetime.fromisoformat(value) if isinstance(value, str) else None


def _str(value: Any) -> str | None:
    return None if value is None else str(value)


@dataclass(frozen=True)
class Upload:
    """A surgery's video or joint log. `info` is what the server found in it: for a video
    `frame_count`, `fps`, `width`, `height`, ...; for a joint log `clock`, `rows`, `columns`, ..."""

    id: str
    kind: str
    size_bytes: int
    sha256: str
    filename: str | None
    content_type: str | None
    created_at: dt.datetime | None
    info: dict[str, Any]
    raw: dict[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Upload:
        return cls(
            id=str(doc["id"]),
            kind=str(doc.get("kind", "")),
            size_bytes=int(doc["size_bytes"]),
            sha256=str(doc["sha256"]),
            filename=_str(doc.get("filename")),
            content_type=_str(doc.get("content_type")),
            created_at=_time(doc.get("created_at")),
            info=dict(doc.get("info") or {}),
            raw=doc,
        )


@dataclass(frozen=True)
class Surgery:
    """A surgery: its description as posted and its uploads (None until uploaded)."""

    id: str
    name: str
    created_at: dt.datetime | None
    description: dict[str, Any] | None
    video: Upload | None
    joints: Upload | None
    raw: dict[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Surgery:
        video, joints = doc.get("video"), doc.get("joints")
        return cls(
            id=str(doc["id"]),
            name=str(doc.get("name", "")),
            created_at=_time(doc.get("created_at")),
            description=doc.get("description"),
            video=Upload.from_json(video) if video else None,
            joints=Upload.from_json(joints) if joints else None,
            raw=doc,
        )


@dataclass(frozen=True)
class JobError:
    """Why a job failed: a one-line `message` that says what happened and what to do."""

    message: str


@dataclass(frozen=True)
class Job:
    """A calibrate, train, segment or pipeline job (docs/api.md, "Jobs")."""

    id: str
    surgery_id: str
    kind: str
    status: str  # queued, running, succeeded, failed, cancelled
    progress: float  # 0 to 1
    phase: str | None
    message: str | None
    error: JobError | None
    result: dict[str, Any] | None  # calibration_id, model_id, segmentation_id
    params: dict[str, Any]
    attempts: int
    cancel_requested: bool
    created_at: dt.datetime | None
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    raw: dict[str, Any] = field(repr=False, compare=False)

    FINISHED = frozenset({"succeeded", "failed", "cancelled"})

    @property
    def finished(self) -> bool:
        return self.status in self.FINISHED

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Job:
        error = doc.get("error")
        return cls(
            id=str(doc["id"]),
            surgery_id=str(doc["surgery_id"]),
            kind=str(doc["kind"]),
            status=str(doc["status"]),
            progress=float(doc.get("progress") or 0.0),
            phase=_str(doc.get("phase")),
            message=_str(doc.get("message")),
            error=JobError(str(error.get("message", ""))) if error else None,
            result=doc.get("result"),
            params=dict(doc.get("params") or {}),
            attempts=int(doc.get("attempts") or 0),
            cancel_requested=bool(doc.get("cancel_requested")),
            created_at=_time(doc.get("created_at")),
            started_at=_time(doc.get("started_at")),
            finished_at=_time(doc.get("finished_at")),
            raw=doc,
        )


@dataclass(frozen=True)
class Calibration:
    """A calibration: `T_cam_robot` (T*, 4x4 row-major, mm) found from `frames`."""

    id: str
    version: int
    job_id: str | None
    T_cam_robot: list[list[float]]
    score: float
    method: str
    frames: list[int]
    config: dict[str, Any]
    elapsed_s: float | None
    created_at: dt.datetime | None
    raw: dict[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Calibration:
        elapsed = doc.get("elapsed_s")
        return cls(
            id=str(doc["id"]),
            version=int(doc["version"]),
            job_id=_str(doc.get("job_id")),
            T_cam_robot=[[float(v) for v in row] for row in doc["T_cam_robot"]],
            score=float(doc["score"]),
            method=str(doc.get("method", "")),
            frames=[int(f) for f in doc.get("frames") or []],
            config=dict(doc.get("config") or {}),
            elapsed_s=None if elapsed is None else float(elapsed),
            created_at=_time(doc.get("created_at")),
            raw=doc,
        )


@dataclass(frozen=True)
class TrainedModel:
    """A trained segmentation model; its checkpoint downloads as safetensors bytes."""

    id: str
    version: int
    job_id: str | None
    calibration_id: str | None
    checkpoint_bytes: int
    config: dict[str, Any]
    metrics: dict[str, Any]
    created_at: dt.datetime | None
    raw: dict[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> TrainedModel:
        return cls(
            id=str(doc["id"]),
            version=int(doc["version"]),
            job_id=_str(doc.get("job_id")),
            calibration_id=_str(doc.get("calibration_id")),
            checkpoint_bytes=int(doc.get("checkpoint_bytes") or 0),
            config=dict(doc.get("config") or {}),
            metrics=dict(doc.get("metrics") or {}),
            created_at=_time(doc.get("created_at")),
            raw=doc,
        )


@dataclass(frozen=True)
class Segmentation:
    """A segmentation: one mask per segmented frame (`encoding` says how the PNGs are coded)."""

    id: str
    version: int
    job_id: str | None
    model_id: str | None
    encoding: str
    frame_count: int
    params: dict[str, Any]
    created_at: dt.datetime | None
    raw: dict[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Segmentation:
        return cls(
            id=str(doc["id"]),
            version=int(doc["version"]),
            job_id=_str(doc.get("job_id")),
            model_id=_str(doc.get("model_id")),
            encoding=str(doc.get("encoding", "")),
            frame_count=int(doc.get("frame_count") or 0),
            params=dict(doc.get("params") or {}),
            created_at=_time(doc.get("created_at")),
            raw=doc,
        )

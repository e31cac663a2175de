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


def _int(value: Any) -> int | None:
    return None if value is None else int(value)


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
    """A surgery: its description as posted and its uploads (None until uploaded).

    `auto_retrain_after`: the number of new corrections after which the server queues a
    retrain by itself; None when it never does (docs/client.md, "Corrections")."""

    id: str
    name: str
    created_at: dt.datetime | None
    description: dict[str, Any] | None
    video: Upload | None
    joints: Upload | None
    auto_retrain_after: int | None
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
            auto_retrain_after=_int(doc.get("auto_retrain_after")),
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


@dataclass(frozen=True)
class CorrectionArm:
    """One arm of a corrected frame: its name, its pixel count in the labeller's mask, and the
    server's `flag` when that mask looks wrong (None when it does not)."""

    name: str
    pixels: int
    flag: str | None

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> CorrectionArm:
        return cls(name=str(doc["name"]), pixels=int(doc["pixels"]), flag=_str(doc.get("flag")))


@dataclass(frozen=True)
class Correction:
    """A frame whose masks a labeller drew or fixed: the server's newest `version` of it, where
    it came from (`source`), and each arm's pixels. `flagged` when an arm's mask looks wrong."""

    frame: int
    version: int
    source: str
    created_at: dt.datetime | None
    arms: list[CorrectionArm]
    flagged: bool
    raw: dict[str, Any] = field(repr=False, compare=False)

    @property
    def flags(self) -> list[str]:
        """The flags of the arms, `arm: flag`, in the arms' order."""
        return [f"{arm.name}: {arm.flag}" for arm in self.arms if arm.flag]

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Correction:
        return cls(
            frame=int(doc["frame"]),
            version=int(doc["version"]),
            source=str(doc.get("source") or ""),
            created_at=_time(doc.get("created_at")),
            arms=[CorrectionArm.from_json(arm) for arm in doc.get("arms") or []],
            flagged=bool(doc.get("flagged")),
            raw=doc,
        )


@dataclass(frozen=True)
class CorrectionsStored:
    """The server's answer to corrections sent: every frame it stored, those of them it flagged
    (stored, but worth a look), and the retrain job they queued (the surgery's
    `auto_retrain_after` reached), or None."""

    stored: list[Correction]
    flagged: list[Correction]
    retrain_job_id: str | None
    raw: dict[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> CorrectionsStored:
        return cls(
            stored=[Correction.from_json(item) for item in doc.get("stored") or []],
            flagged=[Correction.from_json(item) for item in doc.get("flagged") or []],
            retrain_job_id=_str(doc.get("retrain_job_id")),
            raw=doc,
        )


@dataclass(frozen=True)
class SuggestedFrame:
    """A frame worth correcting next, by how much a correction of it would help (`usefulness`,
    higher first) and why, as judged on segmentation `segmentation_id`."""

    frame: int
    usefulness: float
    reason: str
    segmentation_id: str
    raw: dict[str, Any] = field(repr=False, compare=False)

    @classmethod
    def from_json(cls, doc: dict[str, Any], segmentation_id: str) -> SuggestedFrame:
        return cls(
            frame=int(doc["frame"]),
            usefulness=float(doc["usefulness"]),
            reason=str(doc.get("reason") or ""),
            segmentation_id=segmentation_id,
            raw=doc,
        )

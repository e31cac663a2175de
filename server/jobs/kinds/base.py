"""What a job kind is: its params model, the checks before it is queued, its phases."""

from __future__ import annotations

import uuid
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

from pydantic import BaseModel, ValidationError
from sqlalchemy.orm import Session

from ...db.base import Base
from ...db.versioned import VersionedResults
from ...surgeries.models import Surgery
from ..errors import JobInputMissing
from ..params import params_problem
from ..phases import PhaseContext

P = TypeVar("P", bound=BaseModel)
R = TypeVar("R", bound=Base)
# A phase runs with the job's context and params and writes what it made into the job's result.
PhaseRun = Callable[[PhaseContext, P, dict[str, Any]], None]


@dataclass(frozen=True)
class Phase(Generic[P]):
    name: str  # what the job's `phase` says while it runs: calibrate, train or segment
    run: PhaseRun[P]


@dataclass(frozen=True)
class JobKind(Generic[P]):
    """One kind of job.

    `check` runs in the request's transaction before the job is queued: it refuses what cannot
    run yet (a missing upload, frames outside the video, an unknown calibration or model) and
    fills in defaults that depend on the surgery (the latest calibration or model)."""

    name: str
    params: type[P]
    check: Callable[[Session, Surgery, P], None]
    phases: tuple[Phase[P], ...]

    def parse(self, raw: dict[str, Any]) -> P:
        """The params, validated.

        Raises:
            JobParamsInvalid: naming each bad field (`params.iterations`, ...).
        """
        try:
            return self.params.model_validate(raw)
        except ValidationError as exc:
            raise params_problem(self.name, exc) from exc


def named_or_latest(repo: VersionedResults[R], surgery_id: uuid.UUID, result_id: uuid.UUID | None, missing: str) -> R:
    """The surgery's result `result_id` (its not-found problem if it has none), or its latest.

    Raises:
        JobInputMissing: no `result_id` and no result yet; `missing` says what to run first.
    """
    if result_id is not None:
        return repo.require(surgery_id, result_id)
    latest = repo.latest(surgery_id)
    if latest is None:
        raise JobInputMissing(missing)
    return latest


def require_uploads(surgery: Surgery, *, joints: bool) -> int:
    """Refuse a job whose surgery lacks the video (and, with `joints`, the joint log); returns
    the video's frame count.

    Raises:
        JobInputMissing: saying what to upload, and where.
    """
    video = surgery.upload("video")
    base = f"/v1/surgeries/{surgery.id}"
    if joints:
        missing = [what for what, upload in (("video", video), ("joints", surgery.upload("joints"))) if upload is None]
        if missing:
            names = " and ".join("a video" if m == "video" else "a joint log" for m in missing)
            routes = " and ".join(f"PUT {base}/{m}" for m in missing)
            them = "them" if len(missing) > 1 else "it"
            raise JobInputMissing(f"calibration needs {names}: upload {them} first ({routes})")
    if video is None:
        raise JobInputMissing(f"the surgery has no video: upload it first (PUT {base}/video)")
    return int(video.info["frame_count"])

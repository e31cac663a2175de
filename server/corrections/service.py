"""The rules of corrections: what they must fit, how they are stored and flagged, and the
retraining they queue.

A correction replaces nothing: each new one of a frame is the next version, and the newest is
the one calibration and training use. A refused file stores nothing.
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from sqlalchemy.orm import Session

from ssts_engine import io
from ssts_engine.arms import ArmLabeller
from ssts_engine.errors import SstsError
from ssts_engine.field_of_view import field_of_view_from_dict
from ssts_engine.joints import joints_at_frames, parse_joint_log
from ssts_engine.suggestions import FrameDoubt, Suggestion, suggest_frames
from ssts_engine.surgery import Surgery as ParsedSurgery
from ssts_engine.surgery import surgery_from_dict

from ..auth.models import Organisation
from ..calibrations.models import Calibration
from ..calibrations.repository import CalibrationRepository
from ..db import references
from ..jobs.models import Job
from ..jobs.queue import JobQueue
from ..jobs.repository import JobRepository
from ..jobs.service import create_job_for_surgery
from ..runtime import Runtime
from ..segmentations.repository import SegmentationRepository
from ..storage import Storage
from ..surgeries.models import Surgery
from ..surgeries.service import frame_timestamps, get_surgery
from .errors import (
    CorrectionNotFound,
    CorrectionsEmpty,
    CorrectionsLabelsInvalid,
    CorrectionsNeedVideo,
    SuggestionsNeedSegmentation,
)
from .formats import CorrectionTarget, DecodedFrame, decode_corrections
from .models import Correction
from .repository import CorrectionRepository

log = logging.getLogger("ssts.corrections")


# An arm left empty is flagged when its projection at T* shows at least this share of the frame.
FLAG_MIN_SHARE = 0.002
RETRAIN_KIND = "retrain"


@dataclass(frozen=True)
class Stored:
    """What one PUT (or webhook) stored, and the retraining it queued (None if none)."""

    corrections: list[Correction]
    retrain_job: Job | None


def target_of(surgery: Surgery, labels: dict[str, str] | None = None) -> CorrectionTarget:
    """What corrections of `surgery` must fit: its video's frames and its arms.

    Raises:
        CorrectionsNeedVideo: no video yet (frames are matched against it).
    """
    video = surgery.upload("video")
    if video is None:
        raise CorrectionsNeedVideo(
            f"surgery {surgery.id} has no video: corrections are matched to its frames, so upload it first "
            f"(PUT /v1/surgeries/{surgery.id}/video)"
        )
    parsed = surgery_from_dict(surgery.description)
    return CorrectionTarget(
        surgery_id=surgery.id,
        frame_count=int(video.info["frame_count"]),
        width=int(video.info["width"]),
        height=int(video.info["height"]),
        arms=tuple(arm.name for arm in parsed.arms),
        labels=labels or {},
    )


def labels_mapping(text: str | None) -> dict[str, str]:
    """The `labels` query, `label:arm,label:arm`, as a mapping.

    Raises:
        CorrectionsLabelsInvalid: a part without its colon, or a label given twice.
    """
    if not text:
        return {}
    mapping: dict[str, str] = {}
    for part in text.split(","):
        label, sep, arm = part.partition(":")
        label, arm = label.strip(), arm.strip()
        if not sep or not label or not arm:
            raise CorrectionsLabelsInvalid(
                f"labels: '{part}' is not 'label:arm'; give the project's label names for the arms as "
                "labels=Label A:left,Label B:right"
            )
        if label in mapping:
            raise CorrectionsLabelsInvalid(f"labels: '{label}' is given twice")
        mapping[label] = arm
    return mapping


def put_file(
    session: Session,
    runtime: Runtime,
    organisation: Organisation,
    surgery_id: uuid.UUID,
    fmt: str,
    body: bytes,
    labels: dict[str, str],
    source: str,
) -> Stored:
    """Decode a labelling tool's file against the surgery and store every frame it corrects,
    or nothing (any bad entry refuses the whole file).

    Raises:
        SurgeryNotFound, CorrectionsNeedVideo, and the format's problems (`formats.decode_corrections`).
    """
    surgery = get_surgery(session, organisation, surgery_id, lock=True)
    target = target_of(surgery, labels)
    decoded = decode_corrections(fmt, body, target)
    if not decoded:
        raise CorrectionsEmpty(
            f"the {fmt} file holds no annotated frame: export the annotations (with their masks) of the "
            "frames the labellers corrected"
        )
    return store(session, runtime.storage, runtime.queue, surgery, decoded, source,
                 runtime.settings.job_max_attempts)


def suggested_frames(session: Session, surgery_id: uuid.UUID, count: int) -> tuple[uuid.UUID, list[Suggestion]]:
    """The `count` frames most worth correcting, from the latest segmentation's doubts, spread
    over the video, corrected frames left out.

    Raises:
        SuggestionsNeedSegmentation: no segmentation yet, or one made before doubts were kept.
    """
    segmentation = SegmentationRepository(session).latest(surgery_id)
    base = f"/v1/surgeries/{surgery_id}"
    if segmentation is None:
        raise SuggestionsNeedSegmentation(
            f"surgery {surgery_id} has no segmentation: the suggestions come from one; run a segment or "
            f"pipeline job first (POST {base}/jobs)"
        )
    doubts = {m.frame_index: FrameDoubt.from_dict(m.doubt) for m in segmentation.masks if m.doubt is not None}
    if not doubts:
        raise SuggestionsNeedSegmentation(
            f"segmentation {segmentation.id} was made before frames' doubts were kept: run a segment job "
            f"(POST {base}/jobs with kind 'segment') for suggestions"
        )
    corrected = {row.frame_index for row in CorrectionRepository(session).current(surgery_id)}
    return segmentation.id, suggest_frames(doubts, count, exclude=corrected)


def store(
    session: Session,
    storage: Storage,
    queue: JobQueue,
    surgery: Surgery,
    decoded: Sequence[DecodedFrame],
    source: str,
    max_attempts: int,
) -> Stored:
    """Store each decoded frame as its next version, flag arms left empty where the projection
    at T* shows them, and queue a retraining when the surgery's `auto_retrain_after` is reached."""
    parsed = surgery_from_dict(surgery.description)
    frames = [d.frame for d in decoded]
    repo = CorrectionRepository(session)
    versions = repo.next_versions(surgery.id, frames)
    projections = _projections(session, storage, surgery, parsed, frames)
    rows: list[Correction] = []
    for item in decoded:
        key = references.store(session, storage, io.encode_png(item.labels)).key
        arms = _arm_entries(item.labels, parsed, projections.get(item.frame))
        rows.append(
            Correction(
                surgery_id=surgery.id,
                frame_index=item.frame,
                version=versions[item.frame],
                source=source[:200],
                labels_key=key,
                arms=arms,
                flagged=any(a["flag"] is not None for a in arms),
            )
        )
    repo.add_all(rows)
    return Stored(rows, _maybe_retrain(session, queue, surgery, len(rows), max_attempts))


def current(session: Session, organisation: Organisation, surgery_id: uuid.UUID) -> Sequence[Correction]:
    return CorrectionRepository(session).current(get_surgery(session, organisation, surgery_id).id)


def newest_of_frame(session: Session, surgery_id: uuid.UUID, frame: int) -> Correction:
    """The newest correction of `frame`.

    Raises:
        CorrectionNotFound: the frame has none.
    """
    rows = CorrectionRepository(session).of_frame(surgery_id, frame)
    if not rows:
        raise CorrectionNotFound(f"surgery {surgery_id} has no correction of frame {frame}")
    return rows[0]


def delete_frame(session: Session, storage: Storage, surgery_id: uuid.UUID, frame: int) -> None:
    """Remove every version of one frame's correction (its files once that commits).

    Raises:
        CorrectionNotFound: the frame has none.
    """
    keys = CorrectionRepository(session).delete_frame(surgery_id, frame)
    if not keys:
        raise CorrectionNotFound(f"surgery {surgery_id} has no correction of frame {frame}: nothing to delete")
    references.release(session, storage, keys)


def _arm_entries(
    labels: NDArray[np.uint8], parsed: ParsedSurgery, projected: list[NDArray[np.bool_]] | None
) -> list[dict[str, object]]:
    counts = np.bincount(labels.ravel(), minlength=len(parsed.arms) + 1)
    entries: list[dict[str, object]] = []
    for i, arm in enumerate(parsed.arms):
        pixels = int(counts[i + 1])
        flag = None
        if pixels == 0 and projected is not None:
            shown = int(projected[i].sum())
            if shown >= FLAG_MIN_SHARE * labels.size:
                flag = (
                    f"no pixel of '{arm.name}', but the projection at T* shows it over {shown} pixels: "
                    "accepted as 'not visible'; check that the arm is really hidden or out of the view"
                )
        entries.append({"name": arm.name, "pixels": pixels, "flag": flag})
    return entries


def _projections(
    session: Session, storage: Storage, surgery: Surgery, parsed: ParsedSurgery, frames: Sequence[int]
) -> dict[int, list[NDArray[np.bool_]]]:
    """Each arm's projection at the latest T*, kept to its field of view, for the frames the
    joint log covers; empty without a calibration or a joint log (nothing is flagged then)."""
    calibration = CalibrationRepository(session).latest(surgery.id)
    video, joints = surgery.upload("video"), surgery.upload("joints")
    if calibration is None or video is None or joints is None or not frames:
        return {}
    try:
        log_ = parse_joint_log(storage.read_bytes(joints.storage_key), parsed)
        timestamps = frame_timestamps(storage, video)
        wanted = sorted(set(frames))
        arm_joints = joints_at_frames(log_, parsed, timestamps[wanted], wanted)
    except SstsError:
        return {}
    labeller = ArmLabeller(parsed, np.asarray(calibration.T_cam_robot, dtype=np.float64))
    view = _view(calibration, parsed)
    found: dict[int, list[NDArray[np.bool_]]] = {}
    for frame in wanted:
        try:
            per_arm = labeller.silhouettes(arm_joints.for_frame(frame))
        except (SstsError, KeyError):
            continue  # a frame the joint log does not reach is not checked
        found[frame] = [s & view if view is not None else s for s in per_arm]
    return found


def _view(calibration: Calibration, parsed: ParsedSurgery) -> NDArray[np.bool_] | None:
    if calibration.field_of_view is None:
        return None
    return field_of_view_from_dict(calibration.field_of_view).mask(parsed.camera.width, parsed.camera.height)


def _maybe_retrain(
    session: Session, queue: JobQueue, surgery: Surgery, added: int, max_attempts: int
) -> Job | None:
    """Count the new corrections; at `auto_retrain_after` of them, queue a retraining (unless one
    is queued and not started: it will read them all when it starts)."""
    surgery.corrections_pending = (surgery.corrections_pending or 0) + added
    threshold = surgery.auto_retrain_after
    if threshold is None or surgery.corrections_pending < threshold:
        return None
    if CalibrationRepository(session).latest(surgery.id) is None:
        return None  # nothing to train on yet; the count stays until a calibration exists
    waiting = JobRepository(session).queued_of_kind(surgery.id, RETRAIN_KIND)
    surgery.corrections_pending = 0
    if waiting is not None:
        return waiting
    job = create_job_for_surgery(session, queue, surgery, RETRAIN_KIND, {}, max_attempts)
    log.info("surgery %s: %d new corrections, queued retrain job %s", surgery.id, added, job.id)
    return job

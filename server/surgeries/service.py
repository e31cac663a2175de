"""The rules of surgeries and their uploads: what is accepted, what is checked against what.

A surgery's description is checked by the engine's parser; a video by decoding it whole
(`ssts_engine.io.probe_video`) and comparing its frame size with the camera; a zip or tar
of numbered frames is first made a lossless video by the engine
(`ssts_engine.io.convert_frame_archive`); a joint log by the engine's parser against the
robot description and, with a video, by checking that it spans every frame. A refused
upload leaves nothing behind: its staging files are discarded by the caller, and a file
stored during a transaction that rolls back is deleted.
"""

from __future__ import annotations

import json
import tempfile
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from ssts_engine import Camera, JointLog, JointLogError, Surgery, SurgeryFormatError, VideoError, joints_at_frames
from ssts_engine.errors import FrameArchiveError, FrameArchiveTooLarge, FrameSizeMismatch
from ssts_engine.frame_archive import FrameArchiveLimits
from ssts_engine.io import VideoCheck, VideoInfo, convert_frame_archive, frame_archive_format, probe_video
from ssts_engine.joints import parse_joint_log
from ssts_engine.surgery import parse_surgery, surgery_from_dict

from ..auth.models import Organisation
from ..db import references
from ..db.engine import on_rollback
from ..errors import InvalidRequest, UploadTooLarge
from ..storage import StagedObject, Storage, StoredObject
from ..streaming import UploadMeta
from . import models
from .errors import (
    FrameArchiveInvalid,
    JointLogDoesNotCoverVideo,
    JointLogInvalid,
    SurgeryDescriptionInvalid,
    SurgeryNotFound,
    UploadNotFound,
    VideoDoesNotMatchCamera,
    VideoNotCoveredByJointLog,
    VideoUnreadable,
)
from .repository import SurgeryRepository

NAME_MAX_CHARS = 200  # the surgeries.name column
# Timestamps are stored as a file of little-endian float64 seconds, one per frame.
TIMESTAMP_DTYPE = np.dtype("<f8")
# A frame archive has no clock: its frame i is at i / fps seconds.
DEFAULT_ARCHIVE_FPS = 25.0
# A frame archive becomes FFV1 in Matroska (ssts_engine.io.write_lossless_video).
LOSSLESS_CONTENT_TYPE = "video/x-matroska"
# What a frame archive may unpack to. Its images uncompressed: 4 x SSTS_MAX_UPLOAD_BYTES (PNG and
# JPEG barely compress further, so 4 is generous), and at most 32 x the archive's own size, so
# that a small archive of zero-padded images is refused as soon as it inflates past that (a
# zip of OpenCV's lightly compressed PNGs inflates 4-5 x). Its frames decoded, in multiples of SSTS_MAX_UPLOAD_BYTES
# (at worst about the size of the lossless video): JPEG at quality 90 is about a tenth of
# its pixels, so 16 takes any JPEG archive within the upload limit, and bounds a bomb.
ARCHIVE_IMAGE_EXPANSION = 4
ARCHIVE_IMAGE_RATIO = 32
ARCHIVE_PIXEL_EXPANSION = 16
_COPY_BYTES = 1024 * 1024


@dataclass
class StagedVideo:
    """A checked video ready to store: the upload itself, or the lossless video made of its frames.

    `archive` describes the frame archive it was made of (None for a video upload).
    """

    staged: StagedObject
    info: VideoInfo
    content_type: str | None
    archive: dict[str, Any] | None = None


def create_surgery(session: Session, organisation: Organisation, text: bytes) -> models.Surgery:
    """A surgery from its description's JSON text, checked by the engine's parser.

    Raises:
        SurgeryDescriptionInvalid: naming the field at fault (`$` for the document itself).
    """
    try:
        parsed = parse_surgery(text)
    except SurgeryFormatError as exc:
        raise _description_error(exc) from exc
    if len(parsed.name) > NAME_MAX_CHARS:
        raise SurgeryDescriptionInvalid(
            f"name: at most {NAME_MAX_CHARS} characters, got {len(parsed.name)}", field="name"
        )
    description = json.loads(text)  # valid JSON, an object: the parser checked both
    return SurgeryRepository(session).add(
        models.Surgery(organisation_id=organisation.id, name=parsed.name, description=description)
    )


def get_surgery(
    session: Session, organisation: Organisation, surgery_id: uuid.UUID, *, lock: bool = False
) -> models.Surgery:
    """The surgery, if it belongs to `organisation` (another organisation's is not found, not forbidden).

    `lock`: for a change of its uploads, so that two at once queue rather than collide.
    """
    surgery = SurgeryRepository(session).get(organisation.id, surgery_id, lock=lock)
    if surgery is None:
        raise surgery_not_found(surgery_id, organisation.name)
    return surgery


def update_settings(
    session: Session, organisation: Organisation, surgery_id: uuid.UUID, changes: dict[str, Any]
) -> models.Surgery:
    """Apply the settings given (`SurgerySettings` fields); switching automatic retraining on or
    off starts its count of new corrections afresh."""
    surgery = get_surgery(session, organisation, surgery_id, lock=True)
    if "auto_retrain_after" in changes:
        surgery.auto_retrain_after = changes["auto_retrain_after"]
        surgery.corrections_pending = 0
    session.flush()
    return surgery


def surgery_not_found(surgery_id: uuid.UUID, organisation_name: str) -> SurgeryNotFound:
    return SurgeryNotFound(f"no surgery {surgery_id} in organisation {organisation_name!r}")


def list_surgeries(
    session: Session, organisation: Organisation, limit: int, offset: int
) -> tuple[Sequence[models.Surgery], int]:
    repo = SurgeryRepository(session)
    return repo.page(organisation.id, limit, offset), repo.count(organisation.id)


def delete_surgery(session: Session, storage: Storage, organisation: Organisation, surgery_id: uuid.UUID) -> None:
    """Delete the surgery with everything it owns: rows now, its files once that commits."""
    surgery = get_surgery(session, organisation, surgery_id, lock=True)
    keys = references.keys_of_surgery(session, surgery.id)
    SurgeryRepository(session).delete(surgery.id)
    references.release(session, storage, keys)


def parse_description(description: dict[str, Any]) -> Surgery:
    """The engine's surgery from a stored description."""
    try:
        return surgery_from_dict(description)
    except SurgeryFormatError as exc:
        raise _description_error(exc) from exc


def surgery_camera(session: Session, organisation: Organisation, surgery_id: uuid.UUID) -> Camera:
    """The surgery's camera: its frame size bounds what an uploaded frame archive may decode to."""
    return parse_description(get_surgery(session, organisation, surgery_id).description).camera


def _description_error(exc: SurgeryFormatError) -> SurgeryDescriptionInvalid:
    return SurgeryDescriptionInvalid(f"{exc.field}: {exc.message} (see docs/surgery-format.md)", field=exc.field)


def stage_video(
    storage: Storage,
    upload: StagedObject,
    meta: UploadMeta,
    camera: Camera,
    fps: float | None,
    max_upload_bytes: int,
    check: VideoCheck = "keyframes",
) -> StagedVideo:
    """The staged upload as a video to store: a video is read whole (`check`: every packet,
    key frames decoded, or every frame decoded; `SSTS_VIDEO_CHECK`); a zip or tar of numbered
    PNG/JPEG frames (told by its content) is made a lossless video, then decoded whole.

    Needs no database session: this is the slow part, and no transaction waits on it. The
    caller discards the returned staging file, as it does the upload's.

    Raises:
        InvalidRequest: `fps` given with a video, whose container has the timestamps.
        VideoUnreadable: a video that does not decode to the end.
        FrameArchiveInvalid: an archive, or a member of it, that cannot be used.
        VideoDoesNotMatchCamera: an archive frame of another size than the camera's.
        UploadTooLarge: an archive that unpacks past the limits (`ARCHIVE_*_EXPANSION`).
    """
    if frame_archive_format(upload.path) is None:
        if fps is not None:
            raise InvalidRequest(
                "query.fps: only for a zip or tar of frames; a video's frames have the timestamps of its "
                "container: leave fps out",
                errors=[{"field": "query.fps", "message": "only for a frame archive", "type": "value_error"}],
            )
        return StagedVideo(upload, _probe(upload, check), meta.content_type)
    return _stage_frame_archive(storage, upload, camera, DEFAULT_ARCHIVE_FPS if fps is None else fps, max_upload_bytes)


def attach_video(
    session: Session,
    storage: Storage,
    organisation: Organisation,
    surgery_id: uuid.UUID,
    video: StagedVideo,
    meta: UploadMeta,
) -> models.Upload:
    """Make the checked video (`stage_video`) the surgery's video.

    Raises:
        VideoDoesNotMatchCamera: its frame size is not the camera's.
        VideoNotCoveredByJointLog: the surgery's joint log does not span its frames.
    """
    info = video.info
    surgery = get_surgery(session, organisation, surgery_id, lock=True)
    parsed = parse_description(surgery.description)
    camera = parsed.camera
    if (info.width, info.height) != (camera.width, camera.height):
        raise VideoDoesNotMatchCamera(
            f"the video's frames are {info.width}x{info.height} pixels but the surgery's camera "
            f"(camera.width, camera.height) is {camera.width}x{camera.height}; upload the video the camera "
            "intrinsics belong to, or create a surgery whose camera matches this video"
        )
    joints = surgery.upload("joints")
    if joints is not None:
        log = _stored_joint_log(storage, joints, parsed)
        gap = _coverage_gap(log, parsed, info.frame_count, info.timestamps[0], info.timestamps[-1])
        if gap:
            raise VideoNotCoveredByJointLog(
                f"{gap}; the surgery's stored joint log must cover its video: DELETE "
                f"/v1/surgeries/{surgery.id}/joints first, then upload this video and a joint log that covers it"
            )
    stored = _commit(session, storage, video.staged)
    timestamps = references.store(session, storage, info.timestamps.astype(TIMESTAMP_DTYPE).tobytes())
    upload = _upload_row(
        "video", stored, meta.filename, video.content_type,
        timestamps_key=timestamps.key,
        info={
            "frame_count": info.frame_count,
            "fps": info.fps,
            "width": info.width,
            "height": info.height,
            "first_time_s": float(info.timestamps[0]),
            "last_time_s": float(info.timestamps[-1]),
            "source": "video" if video.archive is None else "frame-archive",
            "archive": video.archive,
        },
    )
    _replace(session, storage, surgery, upload)
    return upload


def attach_joints(
    session: Session,
    storage: Storage,
    organisation: Organisation,
    surgery_id: uuid.UUID,
    staged: StagedObject,
    meta: UploadMeta,
) -> models.Upload:
    """Check the staged joint log and make it the surgery's joint log.

    Raises:
        JointLogInvalid: the engine's parser refuses it for this surgery.
        JointLogDoesNotCoverVideo: the surgery has a video whose frames the log does not span.
    """
    surgery = get_surgery(session, organisation, surgery_id, lock=True)
    parsed = parse_description(surgery.description)
    try:
        with staged.path.open("rb") as f:
            log = parse_joint_log(f, parsed)
    except JointLogError as exc:
        raise JointLogInvalid(str(exc)) from exc
    video = surgery.upload("video")
    if video is not None:
        gap = _coverage_gap(
            log, parsed, video.info["frame_count"], video.info["first_time_s"], video.info["last_time_s"]
        )
        if gap:
            raise JointLogDoesNotCoverVideo(f"{gap}; upload a joint log that spans every frame of the video")
    stored = _commit(session, storage, staged)
    upload = _upload_row(
        "joints", stored, meta.filename, meta.content_type,
        info={
            "clock": log.clock,
            "rows": len(log),
            "first": float(log.keys[0]),
            "last": float(log.keys[-1]),
            "columns": list(log.columns),
        },
    )
    _replace(session, storage, surgery, upload)
    return upload


def delete_upload(
    session: Session, storage: Storage, organisation: Organisation, surgery_id: uuid.UUID, kind: str
) -> None:
    surgery = get_surgery(session, organisation, surgery_id, lock=True)
    old = SurgeryRepository(session).delete_upload(surgery, kind)
    if old is None:
        what = "video" if kind == "video" else "joint log"
        raise UploadNotFound(f"surgery {surgery.id} has no {what}")
    references.release(session, storage, _keys(old))


def frame_timestamps(storage: Storage, video: models.Upload) -> np.ndarray[Any, np.dtype[np.float64]]:
    """The video's per-frame timestamps (seconds), as stored at upload."""
    if video.timestamps_key is None:
        raise ValueError(f"upload {video.id} is not a video")
    return np.frombuffer(storage.read_bytes(video.timestamps_key), dtype=TIMESTAMP_DTYPE).astype(np.float64)


def _probe(staged: StagedObject, check: VideoCheck) -> VideoInfo:
    try:
        return probe_video(staged.path, check)
    except VideoError as exc:
        raise VideoUnreadable(
            f"the upload is not a readable video: {_client_message(exc, staged)}", size_bytes=staged.size
        ) from exc


def _stage_frame_archive(
    storage: Storage, upload: StagedObject, camera: Camera, fps: float, max_upload_bytes: int
) -> StagedVideo:
    """Convert the archive beside its staging file, then stage the lossless video for storing."""
    limits = FrameArchiveLimits(
        max_image_bytes=min(ARCHIVE_IMAGE_EXPANSION * max_upload_bytes, ARCHIVE_IMAGE_RATIO * upload.size),
        max_pixel_bytes=ARCHIVE_PIXEL_EXPANSION * max_upload_bytes,
    )
    with tempfile.TemporaryDirectory(dir=upload.path.parent, prefix="frames-") as folder:
        path = Path(folder) / "video.mkv"
        try:
            archive = convert_frame_archive(
                upload.path, path, fps, frame_size=(camera.width, camera.height), limits=limits
            )
        except FrameSizeMismatch as exc:
            raise VideoDoesNotMatchCamera(
                f"the archive's {_client_message(exc, upload)}, the surgery's camera.width x camera.height; "
                "upload the frames the camera intrinsics belong to, or create a surgery whose camera matches them",
                member=exc.member,
            ) from exc
        except FrameArchiveTooLarge as exc:
            limit = {"limit_bytes": exc.limit} if exc.unit == "bytes" else {"limit_entries": exc.limit}
            raise UploadTooLarge(f"the frame archive is too large: {_client_message(exc, upload)}", **limit) from exc
        except FrameArchiveError as exc:
            raise FrameArchiveInvalid(
                f"the frame archive cannot be used: {_client_message(exc, upload)}", member=exc.member
            ) from exc
        info = probe_video(path)  # our own file: a failure here is the server's, not the client's
        if (info.frame_count, info.width, info.height) != (archive.frame_count, archive.width, archive.height):
            raise RuntimeError(f"the lossless video of {archive} decodes to {info}")
        staged = storage.stage()
        try:
            with path.open("rb") as f:
                while chunk := f.read(_COPY_BYTES):
                    staged.write(chunk)
        except BaseException:
            staged.discard()
            raise
    description = {
        "format": archive.format,
        "size_bytes": upload.size,
        "skipped": archive.skipped,
        "first_name": archive.first_name,
        "last_name": archive.last_name,
        "first_number": archive.first_number,
        "last_number": archive.last_number,
        "missing_numbers": archive.missing_numbers,
    }
    return StagedVideo(staged, info, LOSSLESS_CONTENT_TYPE, description)


def _client_message(exc: Exception, staged: StagedObject) -> str:
    """The engine names the file: here that is a staging path, which means nothing to the client."""
    return str(exc).replace(f"{staged.path}: ", "").replace(str(staged.path), "the upload")


def _coverage_gap(log: JointLog, surgery: Surgery, frame_count: int, first_s: float, last_s: float) -> str | None:
    """Why the log does not span frames 0..frame_count-1 (timestamps first_s..last_s), or None."""
    last_frame = frame_count - 1
    # The engine's own rule of coverage (its tolerance at the ends), applied to the two end frames.
    ends = joints_at_frames(log, surgery, np.array([first_s, last_s]), [0, last_frame])
    if bool(ends.covered.all()):
        return None
    lo, hi = ends.log_range
    if log.clock == "time_s":
        return (
            f"the joint log spans time_s {lo:.3f}-{hi:.3f} s but the video's frames 0-{last_frame} "
            f"span {first_s:.3f}-{last_s:.3f} s"
        )
    return f"the joint log spans frames {int(lo)}-{int(hi)} but the video has frames 0-{last_frame}"


def _stored_joint_log(storage: Storage, upload: models.Upload, surgery: Surgery) -> JointLog:
    with storage.open(upload.storage_key) as f:
        return parse_joint_log(f, surgery)


def _commit(session: Session, storage: Storage, staged: StagedObject) -> StoredObject:
    """Move the staged file under its key; deleted again if this transaction rolls back."""
    stored, created = staged.commit()
    if created:
        on_rollback(session, lambda: storage.delete(stored.key))
    return stored


def _upload_row(
    kind: str, stored: StoredObject, filename: str | None, content_type: str | None, **columns: Any
) -> models.Upload:
    """The row of an upload stored as `stored`."""
    return models.Upload(
        kind=kind, storage_key=stored.key, size_bytes=stored.size, sha256=stored.sha256,
        filename=filename, content_type=content_type, **columns,
    )


def _replace(session: Session, storage: Storage, surgery: models.Surgery, upload: models.Upload) -> None:
    old = SurgeryRepository(session).replace_upload(surgery, upload)
    if old is not None:
        references.release(session, storage, _keys(old))


def _keys(upload: models.Upload) -> set[str]:
    return {k for k in (upload.storage_key, upload.timestamps_key) if k}

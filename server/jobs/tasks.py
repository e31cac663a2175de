"""What each job kind does: load its inputs by id, call one engine entry point, save the result.

Each phase reads its inputs in its own session, runs the engine outside any transaction,
stores files, then saves its row in one short transaction that first checks the job is
still this worker's. A re-run of a job replaces what an earlier run of the same job saved
(`job_id` is unique in each result table), so results are never duplicated.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import uuid
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import select
from sqlalchemy.orm import Session

from ssts_engine import io
from ssts_engine.arms import ArmLabeller, split_labels
from ssts_engine.calibration import (
    CalibrationConfig,
    CalibrationFrame,
    calibrate,
    calibration_overview,
)
from ssts_engine.errors import SstsError, VideoError
from ssts_engine.field_of_view import recorded_view
from ssts_engine.frames import default_calibration_frames
from ssts_engine.joints import compact_ranges, joints_at_frames, parse_joint_log, require_coverage
from ssts_engine.segmentation import (
    Segmenter,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    frame_confidence,
    segment_video,
    train,
    training_config,
)
from ssts_engine.surgery import surgery_from_dict

from ..calibrations.models import Calibration
from ..calibrations.repository import CalibrationRepository
from ..db import references
from ..db.engine import on_rollback
from ..exports import store as export_store
from ..exports.service import ARM_LABELS
from ..segmentations.models import Segmentation, SegmentationMask
from ..segmentations.repository import SegmentationRepository
from ..storage import Storage
from ..surgeries.models import Surgery, Upload
from ..surgeries.service import frame_timestamps
from ..trained_models.models import TrainedModel
from ..trained_models.repository import ModelRepository
from .params import CalibrateParams, SegmentParams, TrainParams, frame_indices

SEGMENT_BATCH = 4

Progress = Callable[[float, str], None]


class PhaseContext:
    """What a phase needs from its runner: sessions, storage, settings, progress and the save check."""

    def __init__(
        self,
        *,
        job_id: uuid.UUID,
        surgery_id: uuid.UUID,
        storage: Storage,
        read: Callable[[], AbstractContextManager[Session]],
        save: Callable[[], AbstractContextManager[Session]],
        progress: Progress,
        device: str,
        calibration_workers: int,
    ) -> None:
        self.job_id = job_id
        self.surgery_id = surgery_id
        self.storage = storage
        self.read = read  # a context manager: a session to read inputs
        self.save = save  # a context manager: a session that commits, only while the job is this worker's
        self.progress = progress
        self.device = device
        self.calibration_workers = calibration_workers


class InputGone(SstsError):
    """An input the job was created with is no longer there (deleted meanwhile)."""


class CalibrationFailed(SstsError):
    """The pipeline's calibration was judged failed: it stops before training on labels beside the tool."""


@dataclasses.dataclass(frozen=True)
class SavedCalibration:
    """A calibrate phase's row: its id and version, and the verdict on its T* (None if not judged)."""

    id: uuid.UUID
    version: int
    quality: dict[str, Any] | None


@contextlib.contextmanager
def stored_video(storage: Storage, key: str) -> Iterator[Path]:
    """The surgery's stored video as a local file. The engine's errors name the file by its path,
    which is the server's storage layout: they say "the surgery's stored video" instead."""
    with storage.local_path(key) as path:
        try:
            yield path
        except VideoError as exc:
            what = str(exc).replace(f"{path}: ", "").replace(str(path), "the video")
            raise VideoError(
                f"the surgery's stored video cannot be read ({what}); upload the video again, then run the job again"
            ) from exc


def _inputs(session: Session, surgery_id: uuid.UUID) -> tuple[Surgery, Upload | None, Upload | None]:
    surgery = session.get(Surgery, surgery_id)
    if surgery is None:
        raise InputGone(f"surgery {surgery_id} was deleted")
    return surgery, surgery.upload("video"), surgery.upload("joints")


def run_calibrate(ctx: PhaseContext, params: CalibrateParams) -> SavedCalibration:
    with ctx.read() as session:
        surgery, video, joints = _inputs(session, ctx.surgery_id)
        if video is None or joints is None:
            raise InputGone("the surgery's video or joint log was removed: upload both, then calibrate again")
        parsed = surgery_from_dict(surgery.description)
        timestamps = frame_timestamps(ctx.storage, video)
        frame_count = int(video.info["frame_count"])
        video_key, joints_key = video.storage_key, joints.storage_key
    if params.frames is not None:
        indices = frame_indices(params.frames, frame_count)
    else:
        indices = default_calibration_frames(frame_count)
    log = parse_joint_log(ctx.storage.read_bytes(joints_key), parsed)
    fj = joints_at_frames(log, parsed, timestamps[indices], indices)
    require_coverage(fj)
    with stored_video(ctx.storage, video_key) as video_path:
        images = io.read_frames(video_path, indices)
    frames = [CalibrationFrame(index=i, image=images[i], joints=fj.for_frame(i)) for i in indices]
    config = CalibrationConfig(
        method=params.method,
        iterations=params.iterations,
        seed=params.seed,
        refine=params.refine,
        workers=ctx.calibration_workers,
    )
    ctx.progress(0.0, f"calibrating on {len(frames)} frames")
    result = calibrate(
        parsed,
        frames,
        config,
        lambda p: ctx.progress(
            min(1.0, p.iteration / max(1, p.total)), f"{p.stage} {p.iteration}/{p.total}, best {p.best_score:.3f}"
        ),
    )
    created: set[str] = set()
    trace = _put(ctx.storage, json.dumps(result.to_document()).encode(), created)
    labels = {index: _put(ctx.storage, io.encode_mask_png(mask), created) for index, mask in result.labels.items()}
    overview = _put(ctx.storage, io.encode_png(calibration_overview(parsed, frames, result)), created)
    quality = result.quality.to_dict() if result.quality is not None else None
    with ctx.save() as session:
        on_rollback(session, lambda: _delete_unreferenced(ctx.storage, created))
        _lock_surgery(session, ctx.surgery_id)
        repo = CalibrationRepository(session)
        version, old_keys = _replace_earlier_run(repo, ctx)
        calibration = repo.add(
            Calibration(
                surgery_id=ctx.surgery_id,
                job_id=ctx.job_id,
                version=version,
                T_cam_robot=result.T_cam_robot.tolist(),
                score=float(result.score),
                method=result.method,
                frames=[int(i) for i in result.frames],
                trace_key=trace,
                config={**dataclasses.asdict(config), "f1_prime": float(result.f1_prime)},
                elapsed_s=float(result.elapsed_s),
                quality=quality,
                overview_key=overview,
                field_of_view=result.field_of_view.to_dict() if result.field_of_view is not None else None,
            ),
            labels,
        )
        references.release(session, ctx.storage, old_keys)
        return SavedCalibration(calibration.id, version, quality)


def check_calibration_for_training(surgery_id: uuid.UUID, saved: SavedCalibration) -> None:
    """Refuse to train on a calibration judged failed (its labels lie beside the tool).

    Raises:
        CalibrationFailed: saying why, where to look, and what to change.
    """
    if saved.quality is None or saved.quality.get("verdict") != "failed":
        return
    reasons = "; ".join(saved.quality.get("reasons", ())) or "its label-free checks failed"
    base = f"/v1/surgeries/{surgery_id}"
    raise CalibrationFailed(
        f"the calibration (version {saved.version}, id {saved.id}) failed its checks: {reasons}. The pipeline "
        "stopped before training, since its labels would teach the network the wrong pixels. Look at its "
        f"contact sheet (GET {base}/calibrations/{saved.id}/overview.png); then describe the surgery again "
        "with a better hand_eye_guess or search_bounds that hold the true pose (POST /v1/surgeries), or choose "
        "calibration frames where the arms move in free space (calibrate.frames), and run the pipeline again; "
        "to train on this calibration anyway, post a train job with its calibration_id"
    )


def run_train(ctx: PhaseContext, params: TrainParams, calibration_id: uuid.UUID) -> uuid.UUID:
    with ctx.read() as session:
        _, video, _ = _inputs(session, ctx.surgery_id)
        calibration = CalibrationRepository(session).get(ctx.surgery_id, calibration_id)
        if video is None:
            raise InputGone("the surgery's video was removed: upload it, then train again")
        if calibration is None:
            raise InputGone(f"calibration {calibration_id} is gone: run a calibrate job, then train again")
        label_keys = {label.frame_index: label.storage_key for label in calibration.labels}
        facts = {
            "calibration_id": str(calibration.id),
            "version": calibration.version,
            "T_cam_robot": calibration.T_cam_robot,
            "score": calibration.score,
            "method": calibration.method,
            "frames": calibration.frames,
            **({"field_of_view": calibration.field_of_view} if calibration.field_of_view is not None else {}),
        }
        video_key = video.storage_key
    order = sorted(label_keys)
    masks = [io.decode_mask_png(ctx.storage.read_bytes(label_keys[i])) for i in order]
    with stored_video(ctx.storage, video_key) as video_path:
        frames = io.read_frames(video_path, order)
    config = training_config(
        params.profile, epochs=params.epochs, seed=params.seed, device=ctx.device, grabcut_labels=params.grabcut_labels
    )
    ctx.progress(0.0, f"training on {len(order)} labelled frames")
    images = [frames[i] for i in order]
    fov = recorded_view(facts, images[0])
    trained = train(
        images,
        masks,
        config,
        lambda p: ctx.progress(
            p.epoch / p.total_epochs, f"epoch {p.epoch}/{p.total_epochs}, loss {p.train_loss:.4f}"
        ),
        view=fov,
    )
    data = checkpoint_to_bytes(trained, facts)
    created: set[str] = set()
    checkpoint = _put(ctx.storage, data, created)
    history = trained.history
    metrics = {
        "history": history.to_dict(),
        "best_epoch": history.best_epoch,
        "epochs_run": len(history.train_loss),
        "final_train_loss": history.train_loss[-1] if history.train_loss else None,
        "heldout_iou": history.heldout_iou[history.best_epoch - 1] if history.heldout_iou else None,
        "train_frames": [order[i] for i in trained.train_frames],
        "heldout_frames": [order[i] for i in trained.heldout_frames],
        "device": trained.device,
        "pretrained": trained.pretrained,
        "notices": list(trained.notices),
    }
    with ctx.save() as session:
        on_rollback(session, lambda: _delete_unreferenced(ctx.storage, created))
        _lock_surgery(session, ctx.surgery_id)
        repo = ModelRepository(session)
        version, old_keys = _replace_earlier_run(repo, ctx)
        model = repo.add(
            TrainedModel(
                surgery_id=ctx.surgery_id,
                calibration_id=calibration_id,
                job_id=ctx.job_id,
                version=version,
                checkpoint_key=checkpoint,
                checkpoint_bytes=len(data),
                config={"profile": params.profile, **trained.config.to_dict()},
                metrics=metrics,
            )
        )
        references.release(session, ctx.storage, old_keys)
        return model.id


def run_segment(ctx: PhaseContext, params: SegmentParams, model_id: uuid.UUID) -> uuid.UUID:
    with ctx.read() as session:
        surgery, video, joints = _inputs(session, ctx.surgery_id)
        model = ModelRepository(session).get(ctx.surgery_id, model_id)
        if video is None:
            raise InputGone("the surgery's video was removed: upload it, then segment again")
        if model is None:
            raise InputGone(f"model {model_id} is gone: train a model, then segment again")
        calibration = (
            CalibrationRepository(session).get(ctx.surgery_id, model.calibration_id)
            if model.calibration_id is not None else None
        )
        parsed = surgery_from_dict(surgery.description)
        if len(parsed.arms) > 1 and (joints is None or calibration is None):
            raise InputGone(
                "telling the arms apart needs the joint log and the model's calibration: upload the joint log "
                "(or calibrate and train again), then segment again"
            )
        video_key, checkpoint_key = video.storage_key, model.checkpoint_key
        joints_key = joints.storage_key if joints is not None else None
        T_star = np.asarray(calibration.T_cam_robot if calibration is not None else parsed.T_cam_robot_guess)
        frame_count = int(video.info["frame_count"])
        timestamps = frame_timestamps(ctx.storage, video)
    wanted = frame_indices(params.frames, frame_count) if params.frames is not None else list(range(frame_count))
    labeller = ArmLabeller(parsed, T_star)
    arm_joints = None
    if joints_key is not None:
        log = parse_joint_log(ctx.storage.read_bytes(joints_key), parsed)
        arm_joints = joints_at_frames(log, parsed, timestamps[wanted], wanted)
    arm_names = tuple(arm.name for arm in parsed.arms)
    segmenter = Segmenter(
        checkpoint_from_bytes(ctx.storage.read_bytes(checkpoint_key)), device=ctx.device, batch_size=SEGMENT_BATCH,
        threshold=params.threshold, mixed_precision=params.mixed_precision,
    )
    created: set[str] = set()
    masks: list[SegmentationMask] = []
    encoded: list[export_store.FrameEncoding] = []  # the exports' RLEs, computed once here
    ctx.progress(0.0, f"segmenting {len(wanted)} frames")
    with stored_video(ctx.storage, video_key) as video_path:
        chosen = set(wanted)
        stream = (f for f in io.iter_frames(video_path, wanted[0], wanted[-1] + 1) if f[0] in chosen)
        for result in segment_video(segmenter, stream, params.crf):
            mask = result.mask
            tool = mask != 0
            if arm_joints is not None:
                labels = labeller.label(
                    tool, arm_joints.for_frame(result.index), drop_unreached=params.only_arm_regions
                )
                tool = labels != 0
            else:  # one arm and no joint log: every tool pixel is its
                labels = tool.astype(np.uint8)
            score = frame_confidence(result.probability, tool)
            parts = split_labels(labels, len(arm_names))
            key = _put(ctx.storage, io.encode_png(labels), created)
            masks.append(SegmentationMask(frame_index=result.index, storage_key=key, score=score))
            encoded.append(export_store.encode_frame(
                result.index, io.encode_mask_png(tool), parts, score, float(timestamps[result.index]),
                [_mean_probability(result.probability, part) for part in parts],
            ))
            ctx.progress(len(masks) / len(wanted), f"segmented {len(masks)}/{len(wanted)} frames")
    if len(masks) != len(wanted):  # the upload check counted packets; decoding found fewer frames
        got = {m.frame_index for m in masks}
        missing = [i for i in wanted if i not in got]
        raise SstsError(
            f"the stored video decodes to fewer frames than its upload counted (frames {compact_ranges(missing)} "
            "missing): it is damaged; upload it again (SSTS_VIDEO_CHECK=decode checks every frame at upload)"
        )
    height, width = (int(v) for v in mask.shape) if encoded else (0, 0)
    encodings_key = _put(ctx.storage, export_store.dump(encoded, width, height, arm_names), created)
    with ctx.save() as session:
        on_rollback(session, lambda: _delete_unreferenced(ctx.storage, created))
        _lock_surgery(session, ctx.surgery_id)
        repo = SegmentationRepository(session)
        version, old_keys = _replace_earlier_run(repo, ctx)
        segmentation = repo.add(
            Segmentation(
                surgery_id=ctx.surgery_id,
                model_id=model_id,
                job_id=ctx.job_id,
                version=version,
                encoding=ARM_LABELS,
                params={**params.model_dump(mode="json"), "model_id": str(model_id)},
                frame_count=len(masks),
                encodings_key=encodings_key,
            ),
            masks,
        )
        references.release(session, ctx.storage, old_keys)
        return segmentation.id


def _mean_probability(probability: NDArray[np.float32], where: NDArray[np.bool_]) -> float:
    """The prediction's score: the mean tool probability over the pixels it claims."""
    return float(probability[where].mean()) if where.any() else 0.0


class _ResultRepository(Protocol):
    """What the result repositories (calibrations, models, segmentations) share for re-runs."""

    def of_job(self, job_id: uuid.UUID) -> Any: ...
    def delete(self, row: Any) -> set[str]: ...
    def next_version(self, surgery_id: uuid.UUID) -> int: ...


def _replace_earlier_run(repo: _ResultRepository, ctx: PhaseContext) -> tuple[int, set[str]]:
    """A re-run of the job replaces what an earlier run saved: delete that row, keep its
    version. Returns the version for the new row and the deleted row's files, which the
    caller releases once the new row is added (a file both rows use stays)."""
    old = repo.of_job(ctx.job_id)
    if old is None:
        return repo.next_version(ctx.surgery_id), set()
    return int(old.version), repo.delete(old)


def _put(storage: Storage, data: bytes, created: set[str]) -> str:
    staged = storage.stage()
    try:
        staged.write(data)
        stored, new = staged.commit()
    finally:
        staged.discard()
    if new:
        created.add(stored.key)
    return stored.key


def _delete_unreferenced(storage: Storage, keys: set[str]) -> None:
    for key in sorted(keys):
        storage.delete(key)


def _lock_surgery(session: Session, surgery_id: uuid.UUID) -> None:
    """Hold the surgery's row while a version number is chosen (PostgreSQL; SQLite has one writer)."""
    if session.scalar(select(Surgery.id).where(Surgery.id == surgery_id).with_for_update()) is None:
        raise InputGone(f"surgery {surgery_id} was deleted")

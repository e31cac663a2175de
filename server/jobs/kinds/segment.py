"""`segment`: a trained model's masks for the video's frames, split by arm, with the exports' encodings."""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import Field, field_validator
from sqlalchemy.orm import Session

from ssts_engine import io
from ssts_engine.arms import ArmLabeller, split_labels
from ssts_engine.errors import SstsError
from ssts_engine.joints import compact_ranges, joints_at_frames, parse_joint_log
from ssts_engine.suggestions import frame_doubt, usefulness
from ssts_engine.surgery import surgery_from_dict

from ...calibrations.repository import CalibrationRepository
from ...exports import store as export_store
from ...exports.service import ARM_LABELS
from ...segmentations.models import Segmentation, SegmentationMask
from ...segmentations.repository import SegmentationRepository
from ...surgeries.models import Surgery
from ...surgeries.service import frame_timestamps
from ...trained_models.repository import ModelRepository
from ..params import Frames, JobParams, check_frames_form, check_job_frames, frame_indices
from ..phases import InputGone, PhaseContext, put, saving, still_there, stored_video, surgery_inputs
from .base import JobKind, Phase, named_or_latest, require_uploads


class SegmentParams(JobParams):
    frames: Frames | None = Field(default=None, description="0-based frames; default: every frame.")
    crf: bool = Field(default=False, description="Dense-CRF post-processing with the frame as appearance term.")
    threshold: float | None = Field(
        default=None, gt=0, lt=1,
        description=(
            "Tool probability from which a pixel is tool (without the CRF); "
            "default: the model's (0.75 for the fast profile, 0.5 for the paper's)."
        ),
    )
    only_arm_regions: bool = Field(
        default=True,
        description="Drop the regions of a frame's segmentation that no arm's projection (at T*, from the "
        "frame's joints) overlaps: another instrument, a highlight. Needs the joint log.",
    )
    mixed_precision: bool | None = Field(
        default=None,
        description="float16 on CUDA, bfloat16 on a CPU with AMX (about twice as fast; masks move by a few "
        "pixels in ten thousand); false: float32 everywhere; default: on CUDA only.",
    )
    model_id: uuid.UUID | None = Field(default=None, description="The model to segment with; default: the latest.")

    _frames = field_validator("frames")(check_frames_form)


def segments_with_its_own_model(value: SegmentParams) -> SegmentParams:
    """The `segment` params of a kind that trains the model it segments with (pipeline, retrain)."""
    if value.model_id is not None:
        raise ValueError("this job segments with the model it trains: leave model_id out")
    return value


def check(session: Session, surgery: Surgery, params: SegmentParams) -> None:
    """The frames lie in the video; the model to segment with: the one named, or the surgery's latest."""
    check_job_frames(params.frames, require_uploads(surgery, joints=False), "frames")
    params.model_id = named_or_latest(
        ModelRepository(session), surgery.id, params.model_id,
        "segmentation needs a trained model and the surgery has none: run a train job first "
        f"(POST /v1/surgeries/{surgery.id}/jobs with kind 'train'), or a pipeline",
    ).id


SEGMENT_BATCH = 4


def run_segment(ctx: PhaseContext, params: SegmentParams, model_id: uuid.UUID) -> uuid.UUID:
    # Here, not at the top: the API processes look the kind up without importing the network's torch.
    from ssts_engine.segmentation import Segmenter, checkpoint_from_bytes, segment_video

    with ctx.read() as session:
        surgery, uploaded_video, joints = surgery_inputs(session, ctx.surgery_id)
        video = still_there(uploaded_video, "the surgery's video was removed: upload it, then segment again")
        model = still_there(ModelRepository(session).get(ctx.surgery_id, model_id),
                            f"model {model_id} is gone: train a model, then segment again")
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
            projection = (
                np.logical_or.reduce(labeller.silhouettes(arm_joints.for_frame(result.index)))
                if arm_joints is not None else None
            )
            doubt = frame_doubt(result.probability, tool, projection, segmenter.threshold)
            # How sure the product is of the frame: Label Studio lists the lowest first, the most worth correcting.
            score = 1.0 - usefulness(doubt)
            parts = split_labels(labels, len(arm_names))
            key = put(ctx.storage, io.encode_png(labels), created)
            masks.append(SegmentationMask(frame_index=result.index, storage_key=key, score=score,
                                          doubt=doubt.to_dict()))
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
    encodings_key = put(ctx.storage, export_store.dump(encoded, width, height, arm_names), created)
    with saving(ctx, SegmentationRepository, created) as (repo, owner):
        segmentation = repo.add(
            Segmentation(
                **owner,
                model_id=model_id,
                encoding=ARM_LABELS,
                params={**params.model_dump(mode="json"), "model_id": str(model_id)},
                frame_count=len(masks),
                encodings_key=encodings_key,
            ),
            masks,
        )
    return segmentation.id


def _mean_probability(probability: NDArray[np.float32], where: NDArray[np.bool_]) -> float:
    """The prediction's score: the mean tool probability over the pixels it claims."""
    return float(probability[where].mean()) if where.any() else 0.0


def record(ctx: PhaseContext, params: SegmentParams, result: dict[str, Any], model_id: uuid.UUID) -> None:
    """Run the phase with `model_id` and write the segmentation's id into the job's result."""
    result["segmentation_id"] = str(run_segment(ctx, params, model_id))


def _phase(ctx: PhaseContext, params: SegmentParams, result: dict[str, Any]) -> None:
    assert params.model_id is not None  # `check` filled it in
    record(ctx, params, result, params.model_id)


KIND = JobKind("segment", SegmentParams, check, (Phase("segment", _phase),))

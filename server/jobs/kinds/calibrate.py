"""`calibrate`: T* from the surgery's frames and joint log, its labels, its verdict and contact sheet."""

from __future__ import annotations

import dataclasses
import json
import uuid
from typing import Any, Literal

from pydantic import Field, StrictInt, field_validator
from sqlalchemy.orm import Session

from ssts_engine import io
from ssts_engine.calibration import CalibrationConfig, CalibrationFrame, calibrate, calibration_overview
from ssts_engine.corrections import CorrectedFrame
from ssts_engine.errors import SstsError
from ssts_engine.frames import default_calibration_frames
from ssts_engine.joints import joints_at_frames, parse_joint_log, require_coverage
from ssts_engine.surgery import surgery_from_dict

from ...calibrations.models import Calibration
from ...calibrations.repository import CalibrationRepository
from ...corrections.repository import CorrectionRepository
from ...surgeries.models import Surgery
from ...surgeries.service import frame_timestamps
from ..params import SEED_LIMIT, Frames, JobParams, check_frames_form, check_job_frames, frame_indices
from ..phases import InputGone, PhaseContext, put, saving, stored_video, surgery_inputs
from .base import JobKind, Phase, require_uploads


class CalibrateParams(JobParams):
    frames: Frames | None = Field(
        default=None, description="0-based frames, e.g. [0, 7, 14] or \"0-59\"; default: 19 of the first fifth."
    )
    iterations: StrictInt | None = Field(default=None, ge=1, le=1_000_000, description="Branch-and-bound iterations.")
    seed: StrictInt = Field(default=0, ge=0, lt=SEED_LIMIT)
    method: Literal["robust", "paper"] = "robust"
    refine: bool = Field(default=True, description="Local refinement after the global search.")
    use_corrections: bool = Field(
        default=True,
        description="Anchor the search on the labellers' corrections: their agreement with the projection joins "
        "the label-free cost and the search reaches guesses far outside search_bounds; false calibrates "
        "label-free, to compare.",
    )

    _frames = field_validator("frames")(check_frames_form)


def check(session: Session, surgery: Surgery, params: CalibrateParams) -> None:
    check_job_frames(params.frames, require_uploads(surgery, joints=True), "frames")


class CalibrationFailed(SstsError):
    """The pipeline's calibration was judged failed: it stops before training on labels beside the tool."""


@dataclasses.dataclass(frozen=True)
class SavedCalibration:
    """A calibrate phase's row: its id and version, and the verdict on its T* (None if not judged)."""

    id: uuid.UUID
    version: int
    quality: dict[str, Any] | None
    corrections_used: int = 0


def run_calibrate(ctx: PhaseContext, params: CalibrateParams) -> SavedCalibration:
    with ctx.read() as session:
        surgery, video, joints = surgery_inputs(session, ctx.surgery_id)
        if video is None or joints is None:
            raise InputGone("the surgery's video or joint log was removed: upload both, then calibrate again")
        parsed = surgery_from_dict(surgery.description)
        timestamps = frame_timestamps(ctx.storage, video)
        frame_count = int(video.info["frame_count"])
        video_key, joints_key = video.storage_key, joints.storage_key
        correction_keys = (
            {row.frame_index: row.labels_key for row in CorrectionRepository(session).current(ctx.surgery_id)}
            if params.use_corrections else {}
        )
    if params.frames is not None:
        indices = frame_indices(params.frames, frame_count)
    else:
        indices = default_calibration_frames(frame_count)
    read = sorted(set(indices) | set(correction_keys))
    log = parse_joint_log(ctx.storage.read_bytes(joints_key), parsed)
    fj = joints_at_frames(log, parsed, timestamps[read], read)
    require_coverage(fj)
    with stored_video(ctx.storage, video_key) as video_path:
        images = io.read_frames(video_path, read)
    frames = [CalibrationFrame(index=i, image=images[i], joints=fj.for_frame(i)) for i in indices]
    corrections = [
        CorrectedFrame(index=i, image=images[i], joints=fj.for_frame(i),
                       labels=io.decode_png(ctx.storage.read_bytes(key)))
        for i, key in sorted(correction_keys.items())
    ]
    config = CalibrationConfig(
        method=params.method,
        iterations=params.iterations,
        seed=params.seed,
        refine=params.refine,
        workers=ctx.calibration_workers,
    )
    anchored = f", anchored by {len(corrections)} corrected frames" if corrections else ""
    ctx.progress(0.0, f"calibrating on {len(frames)} frames{anchored}")
    result = calibrate(
        parsed,
        frames,
        config,
        lambda p: ctx.progress(
            min(1.0, p.iteration / max(1, p.total)), f"{p.stage} {p.iteration}/{p.total}, best {p.best_score:.3f}"
        ),
        corrections=corrections,
    )
    created: set[str] = set()
    trace = put(ctx.storage, json.dumps(result.to_document()).encode(), created)
    labels = {index: put(ctx.storage, io.encode_mask_png(mask), created) for index, mask in result.labels.items()}
    overview = put(ctx.storage, io.encode_png(calibration_overview(parsed, frames, result)), created)
    quality = result.quality.to_dict() if result.quality is not None else None
    with saving(ctx, CalibrationRepository, created) as (repo, owner):
        calibration = repo.add_with_labels(
            Calibration(
                **owner,
                T_cam_robot=result.T_cam_robot.tolist(),
                score=float(result.score),
                method=result.method,
                frames=[int(i) for i in result.frames],
                trace_key=trace,
                config={
                    **dataclasses.asdict(config),
                    "f1_prime": float(result.f1_prime),
                    "corrections_used": [int(i) for i in result.corrections_used],
                    "correction_agreement": result.correction_agreement,
                },
                elapsed_s=float(result.elapsed_s),
                quality=quality,
                overview_key=overview,
                field_of_view=result.field_of_view.to_dict() if result.field_of_view is not None else None,
            ),
            labels,
        )
    return SavedCalibration(calibration.id, owner["version"], quality, len(result.corrections_used))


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


def record(ctx: PhaseContext, params: CalibrateParams, result: dict[str, Any]) -> SavedCalibration:
    """Run the phase and write the calibration's id and verdict into the job's result."""
    saved = run_calibrate(ctx, params)
    result["calibration_id"] = str(saved.id)
    result["calibration_corrections_used"] = saved.corrections_used
    if saved.quality is not None:
        result["calibration_quality"] = {k: saved.quality[k] for k in ("verdict", "reasons")}
    return saved


def _phase(ctx: PhaseContext, params: CalibrateParams, result: dict[str, Any]) -> None:
    record(ctx, params, result)


KIND = JobKind("calibrate", CalibrateParams, check, (Phase("calibrate", _phase),))

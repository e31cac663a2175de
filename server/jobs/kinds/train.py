"""`train`: the segmentation network fine-tuned on a calibration's labels."""

from __future__ import annotations

import uuid
from typing import Any, Literal

from pydantic import Field, StrictInt
from sqlalchemy.orm import Session

from ssts_engine import io
from ssts_engine.corrections import merge_training_labels
from ssts_engine.field_of_view import recorded_view

from ...calibrations.repository import CalibrationRepository
from ...corrections.repository import CorrectionRepository
from ...surgeries.models import Surgery
from ...trained_models.models import TrainedModel
from ...trained_models.repository import ModelRepository
from ..params import SEED_LIMIT, JobParams
from ..phases import PhaseContext, put, saving, still_there, stored_video, surgery_inputs
from .base import JobKind, Phase, named_or_latest, require_uploads


class TrainParams(JobParams):
    profile: Literal["fast", "paper"] = "fast"
    epochs: StrictInt | None = Field(default=None, ge=1, le=100_000, description="Override the profile's epoch count.")
    grabcut_labels: bool | None = Field(
        default=None,
        description="Refine the calibration's labels with GrabCut (seeded by each label) before training; "
        "default: the profile's (fast: on, paper: off).",
    )
    seed: StrictInt = Field(default=0, ge=0, lt=SEED_LIMIT)
    calibration_id: uuid.UUID | None = Field(
        default=None, description="The calibration whose labels to train on; default: the latest."
    )
    use_corrections: bool = Field(
        default=True,
        description="Train on the labellers' corrections too: a corrected frame's mask replaces the "
        "calibration's label of that frame, and weighs more; false trains on the calibration's labels alone.",
    )


def check(session: Session, surgery: Surgery, params: TrainParams) -> None:
    """The calibration to train on: the one named, or the surgery's latest."""
    require_uploads(surgery, joints=False)
    params.calibration_id = named_or_latest(
        CalibrationRepository(session), surgery.id, params.calibration_id,
        "training needs a calibration's labels and the surgery has none: run a calibrate job first "
        f"(POST /v1/surgeries/{surgery.id}/jobs with kind 'calibrate')",
    ).id


def run_train(ctx: PhaseContext, params: TrainParams, calibration_id: uuid.UUID) -> tuple[uuid.UUID, int]:
    """Train, save the model; returns its id and how many corrected frames it trained on."""
    # Here, not at the top: the API processes look the kind up without importing the network's torch.
    from ssts_engine.segmentation import checkpoint_to_bytes, train, training_config

    with ctx.read() as session:
        _, uploaded_video, _ = surgery_inputs(session, ctx.surgery_id)
        video = still_there(uploaded_video, "the surgery's video was removed: upload it, then train again")
        calibration = still_there(CalibrationRepository(session).get(ctx.surgery_id, calibration_id),
                                  f"calibration {calibration_id} is gone: run a calibrate job, then train again")
        label_keys = {label.frame_index: label.storage_key for label in calibration.labels}
        correction_keys = (
            {row.frame_index: row.labels_key for row in CorrectionRepository(session).current(ctx.surgery_id)}
            if params.use_corrections else {}
        )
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
    labels = merge_training_labels(
        {i: io.decode_mask_png(ctx.storage.read_bytes(key)) for i, key in label_keys.items()},
        {i: io.decode_png(ctx.storage.read_bytes(key)) for i, key in correction_keys.items()},
    )
    order = list(labels.frames)
    with stored_video(ctx.storage, video_key) as video_path:
        frames = io.read_frames(video_path, order)
    config = training_config(
        params.profile, epochs=params.epochs, seed=params.seed, device=ctx.device, grabcut_labels=params.grabcut_labels
    )
    corrected = labels.corrected_count
    ctx.progress(0.0, f"training on {len(order)} labelled frames ({corrected} corrected)")
    images = [frames[i] for i in order]
    fov = recorded_view(facts, images[0])
    trained = train(
        images,
        list(labels.masks),
        config,
        lambda p: ctx.progress(
            p.epoch / p.total_epochs, f"epoch {p.epoch}/{p.total_epochs}, loss {p.train_loss:.4f}"
        ),
        view=fov,
        # Without corrections the call is the one it always was (the same weights for a seed).
        corrected=list(labels.corrected) if corrected else None,
    )
    data = checkpoint_to_bytes(trained, facts)
    created: set[str] = set()
    checkpoint = put(ctx.storage, data, created)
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
        "corrections_used": corrected,
        "corrected_frames": [i for i, c in zip(order, labels.corrected, strict=True) if c],
    }
    with saving(ctx, ModelRepository, created) as (repo, owner):
        model = repo.add(
            TrainedModel(
                **owner,
                calibration_id=calibration_id,
                checkpoint_key=checkpoint,
                checkpoint_bytes=len(data),
                config={"profile": params.profile, **trained.config.to_dict()},
                metrics=metrics,
            )
        )
    return model.id, corrected


def record(ctx: PhaseContext, params: TrainParams, result: dict[str, Any], calibration_id: uuid.UUID) -> None:
    """Run the phase on `calibration_id`'s labels (and the corrections) and write the model's id and
    the number of corrected frames it trained on into the job's result."""
    model_id, corrected = run_train(ctx, params, calibration_id)
    result["model_id"] = str(model_id)
    result["corrections_used"] = corrected


def _phase(ctx: PhaseContext, params: TrainParams, result: dict[str, Any]) -> None:
    assert params.calibration_id is not None  # `check` filled it in
    record(ctx, params, result, params.calibration_id)


KIND = JobKind("train", TrainParams, check, (Phase("train", _phase),))

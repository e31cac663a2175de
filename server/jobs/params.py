"""The params of each job kind, mirroring the CLI (`ssts calibrate|train|segment`).

Frames are 0-based: a list of indices, or a string of indices and inclusive `a-b` ranges
("0-4", "0,7,14"), as the CLI's `--frames`.
"""

from __future__ import annotations

import uuid
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ssts_engine import SstsError
from ssts_engine.frames import parse_frame_selection

from .errors import JobParamsInvalid

JobKind = Literal["calibrate", "train", "segment", "pipeline"]
Frames = list[int] | str
# Pydantic names the member of a union in an error's location ("frames.str"); the field is enough.
_UNION_MEMBERS = ("str", "int", "list[int]")


class _Params(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _check_frames(value: Frames | None) -> Frames | None:
    if isinstance(value, list) and not value:
        raise ValueError("select at least one frame")
    if isinstance(value, list) and any(i < 0 for i in value):
        raise ValueError(f"frames are 0-based indices, got {min(value)}")
    if isinstance(value, str):
        try:
            parse_frame_selection(value, 2**31)  # the form only; the range is checked against the video
        except SstsError as exc:
            raise ValueError(str(exc)) from exc
    return value


class CalibrateParams(_Params):
    frames: Frames | None = Field(
        default=None, description="0-based frames, e.g. [0, 7, 14] or \"0-59\"; default: 19 of the first fifth."
    )
    iterations: int | None = Field(default=None, ge=1, le=1_000_000, description="Branch-and-bound iterations.")
    seed: int = Field(default=0, ge=0)
    method: Literal["robust", "paper"] = "robust"
    refine: bool = Field(default=True, description="Local refinement after the global search.")

    _frames = field_validator("frames")(_check_frames)


class TrainParams(_Params):
    profile: Literal["fast", "paper"] = "fast"
    epochs: int | None = Field(default=None, ge=1, le=100_000, description="Override the profile's epoch count.")
    grabcut_labels: bool | None = Field(
        default=None,
        description="Refine the calibration's labels with GrabCut (seeded by each label) before training; "
        "default: the profile's (fast: on, paper: off).",
    )
    seed: int = Field(default=0, ge=0)
    calibration_id: uuid.UUID | None = Field(
        default=None, description="The calibration whose labels to train on; default: the latest."
    )


class SegmentParams(_Params):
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

    _frames = field_validator("frames")(_check_frames)


class PipelineParams(_Params):
    calibrate: CalibrateParams = Field(default_factory=CalibrateParams)
    train: TrainParams = Field(default_factory=TrainParams)
    segment: SegmentParams = Field(default_factory=SegmentParams)

    @field_validator("train")
    @classmethod
    def _no_calibration_id(cls, value: TrainParams) -> TrainParams:
        if value.calibration_id is not None:
            raise ValueError("a pipeline trains on its own calibration: leave calibration_id out")
        return value

    @field_validator("segment")
    @classmethod
    def _no_model_id(cls, value: SegmentParams) -> SegmentParams:
        if value.model_id is not None:
            raise ValueError("a pipeline segments with its own model: leave model_id out")
        return value


AnyParams = CalibrateParams | TrainParams | SegmentParams | PipelineParams
PARAMS: dict[str, type[AnyParams]] = {
    "calibrate": CalibrateParams,
    "train": TrainParams,
    "segment": SegmentParams,
    "pipeline": PipelineParams,
}


def parse_params(kind: str, params: dict[str, Any]) -> AnyParams:
    """The params of `kind`, validated.

    Raises:
        JobParamsInvalid: naming each bad field (`params.iterations`, ...).
    """
    try:
        return PARAMS[kind].model_validate(params)
    except ValidationError as exc:
        errors: list[dict[str, str]] = []
        for e in exc.errors():
            loc = [str(p) for p in e["loc"]]
            cut = next((i for i, p in enumerate(loc) if p in _UNION_MEMBERS), len(loc))
            field = ".".join(["params", *loc[:cut]])
            if cut < len(loc) and any(x["field"] == field for x in errors):
                continue  # one message per field: the value fits no member of the union
            message = e["msg"].removeprefix("Value error, ")
            if cut < len(loc):
                message = "expected a list of 0-based frame indices or a string such as '0-4' or '0,7,14'"
            errors.append({"field": field, "message": message, "type": e["type"]})
        detail = "; ".join(f"{e['field']}: {e['message']}" for e in errors[:5])
        raise JobParamsInvalid(f"{kind} job: {detail}", errors=errors) from exc


def frame_indices(frames: Frames, frame_count: int) -> list[int]:
    """The selected 0-based frames of a video of `frame_count` frames, sorted.

    Raises:
        SstsError: frames outside the video (the message names them).
    """
    if isinstance(frames, str):
        return parse_frame_selection(frames, frame_count)
    return parse_frame_selection(",".join(str(i) for i in frames), frame_count)

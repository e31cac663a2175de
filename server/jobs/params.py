"""The params of each job kind, mirroring the CLI (`ssts calibrate|train|segment`).

Frames are 0-based: a list of indices, or a string of indices and inclusive `a-b` ranges
("0-4", "0,7,14"), as the CLI's `--frames`. Every number has its bounds in the schema (and so in
OpenAPI): a list holds at most `MAX_SELECTION_PARTS` indices, a string at most as many parts.
"""

from __future__ import annotations

import uuid
from typing import Annotated, Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    StrictInt,
    Tag,
    ValidationError,
    field_validator,
)
from pydantic_core import ErrorDetails

from ssts_engine import SstsError
from ssts_engine.frames import (
    MAX_FRAME_COUNT,
    MAX_SELECTION_CHARS,
    MAX_SELECTION_PARTS,
    check_frame_indices,
    parse_frame_ranges,
    parse_frame_selection,
)

from .errors import JobParamsInvalid

JobKind = Literal["calibrate", "train", "segment", "pipeline"]
# Seeds lie below torch.manual_seed's limit (numpy takes any); OpenAPI writes it exactly, as a float.
SEED_LIMIT = 2**64
_FRAMES_EXPECTED = "expected a list of 0-based frame indices or a string such as '0-4' or '0,7,14'"


def _frames_form(value: object) -> str | None:
    return "list" if isinstance(value, list) else "str" if isinstance(value, str) else None


# Integers are strict (StrictInt) here and below: JSON's false is not frame 0, nor "7" frame 7.
FrameList = Annotated[
    list[Annotated[StrictInt, Field(ge=0, lt=MAX_FRAME_COUNT)]], Field(min_length=1, max_length=MAX_SELECTION_PARTS)
]
FrameText = Annotated[str, Field(max_length=MAX_SELECTION_CHARS)]
# The form is told by the value's JSON type, so an error comes from that form only.
Frames = Annotated[
    Annotated[FrameList, Tag("list")] | Annotated[FrameText, Tag("str")],
    Discriminator(_frames_form, custom_error_type="frames_type", custom_error_message=_FRAMES_EXPECTED),
]
_FRAMES_FORMS = ("list", "str")


class _Params(BaseModel):
    model_config = ConfigDict(extra="forbid")


def _check_frames(value: list[int] | str | None) -> list[int] | str | None:
    if isinstance(value, str):
        try:
            parse_frame_ranges(value, None)  # the form only; the range is checked against the video
        except SstsError as exc:
            raise ValueError(str(exc)) from exc
    return value


class CalibrateParams(_Params):
    frames: Frames | None = Field(
        default=None, description="0-based frames, e.g. [0, 7, 14] or \"0-59\"; default: 19 of the first fifth."
    )
    iterations: StrictInt | None = Field(default=None, ge=1, le=1_000_000, description="Branch-and-bound iterations.")
    seed: StrictInt = Field(default=0, ge=0, lt=SEED_LIMIT)
    method: Literal["robust", "paper"] = "robust"
    refine: bool = Field(default=True, description="Local refinement after the global search.")

    _frames = field_validator("frames")(_check_frames)


class TrainParams(_Params):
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
    on_failed_calibration: Literal["stop", "continue"] = Field(
        default="stop",
        description="A calibration judged failed (quality.verdict): stop before training with its reasons "
        "as the job's error, or train on its labels anyway.",
    )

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
            form = next((i for i, p in enumerate(loc) if p in _FRAMES_FORMS and i > 0 and loc[i - 1] == "frames"), None)
            field = ".".join(["params", *loc[:form]])
            message = e["msg"].removeprefix("Value error, ") if form is None else _frames_message(e)
            errors.append({"field": field, "message": message, "type": e["type"]})
        detail = "; ".join(f"{e['field']}: {e['message']}" for e in errors[:5])
        raise JobParamsInvalid(f"{kind} job: {detail}", errors=errors) from exc


def _frames_message(error: ErrorDetails) -> str:
    """A frame list's or selection's error, in the words of frames rather than of JSON types."""
    value, context = error["input"], error.get("ctx", {})
    messages = {
        "too_short": "select at least one frame",
        "greater_than_equal": f"frames are 0-based indices, got {value}",
        "less_than": f"frame indices lie below {MAX_FRAME_COUNT}, got {value}",
        "too_long": f"a frame list holds at most {MAX_SELECTION_PARTS} indices, got {context.get('actual_length')}: "
        "select frames with a string of a-b ranges such as '0-299'",
        "string_too_long": f"a frame selection has at most {MAX_SELECTION_CHARS} characters: use a-b ranges "
        "such as '0-299'",
    }
    return messages.get(error["type"], error["msg"].removeprefix("Value error, "))


def check_frames(frames: list[int] | str, frame_count: int) -> None:
    """Check that the frames lie in a video of `frame_count` frames, without listing a range's frames.

    Raises:
        SstsError: frames outside the video (the message names them).
    """
    if isinstance(frames, str):
        parse_frame_ranges(frames, frame_count)
    else:
        check_frame_indices(frames, frame_count)


def frame_indices(frames: list[int] | str, frame_count: int) -> list[int]:
    """The selected 0-based frames of a video of `frame_count` frames, sorted.

    Raises:
        SstsError: frames outside the video (the message names them).
    """
    if isinstance(frames, str):
        return parse_frame_selection(frames, frame_count)
    return check_frame_indices(frames, frame_count)

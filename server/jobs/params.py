"""What the params of every job kind share: frame selections and their errors.

Frames are 0-based: a list of indices, or a string of indices and inclusive `a-b` ranges
("0-4", "0,7,14"), as the CLI's `--frames`. Every number has its bounds in the schema (and so in
OpenAPI): a list holds at most `MAX_SELECTION_PARTS` indices, a string at most as many parts.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    StrictInt,
    Tag,
    ValidationError,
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


class JobParams(BaseModel):
    """The params of a kind: unknown fields are refused."""

    model_config = ConfigDict(extra="forbid")


def check_frames_form(value: list[int] | str | None) -> list[int] | str | None:
    """A params model's validator of a frame selection's form (its range is checked against the video)."""
    if isinstance(value, str):
        try:
            parse_frame_ranges(value, None)  # the form only; the range is checked against the video
        except SstsError as exc:
            raise ValueError(str(exc)) from exc
    return value


def params_problem(kind: str, exc: ValidationError) -> JobParamsInvalid:
    """The problem a kind's params' validation error makes, naming each bad field (`params.iterations`, ...)."""
    errors: list[dict[str, str]] = []
    for e in exc.errors():
        loc = [str(p) for p in e["loc"]]
        form = next((i for i, p in enumerate(loc) if p in _FRAMES_FORMS and i > 0 and loc[i - 1] == "frames"), None)
        field = ".".join(["params", *loc[:form]])
        message = e["msg"].removeprefix("Value error, ") if form is None else _frames_message(e)
        errors.append({"field": field, "message": message, "type": e["type"]})
    detail = "; ".join(f"{e['field']}: {e['message']}" for e in errors[:5])
    return JobParamsInvalid(f"{kind} job: {detail}", errors=errors)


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


def check_job_frames(frames: list[int] | str | None, frame_count: int, field: str) -> None:
    """`check_frames` before a job is queued, its refusal naming the params' field.

    Raises:
        JobParamsInvalid: frames outside the video.
    """
    if frames is None:
        return
    try:
        check_frames(frames, frame_count)
    except SstsError as exc:
        raise JobParamsInvalid(
            f"params.{field}: {exc}", errors=[{"field": f"params.{field}", "message": str(exc), "type": "frames"}]
        ) from exc

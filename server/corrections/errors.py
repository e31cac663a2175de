"""What the corrections routes refuse, each with a detail that says what to fix."""

from ..errors import BadRequest, NotFound, ProblemError, UnprocessableContent


class CorrectionsFormatUnknown(BadRequest):
    """`format` is not one of the corrections formats (`formats.FORMATS`)."""

    slug = "corrections-format-unknown"
    title = "Unknown corrections format"


class CorrectionsUnreadable(UnprocessableContent):
    """The file is not what its format says (not JSON, XML or a zip, a malformed RLE); `entry` names where."""

    slug = "corrections-unreadable"
    title = "Corrections file cannot be read"


class CorrectionsUnmatched(UnprocessableContent):
    """Entries of the file match no frame of this surgery's video; `entries` names them."""

    slug = "corrections-unmatched"
    title = "Corrections match no frame"


class CorrectionsUnknownLabels(UnprocessableContent):
    """Labels of the file name no arm of the surgery; `labels` lists them, `arms` the surgery's arms."""

    slug = "corrections-unknown-labels"
    title = "Corrections carry unknown labels"


class CorrectionsWrongSize(UnprocessableContent):
    """An image or mask of the file is not the size of the video's frames; `size` and `frame_size` say both."""

    slug = "corrections-wrong-size"
    title = "Corrections of another frame size"


class CorrectionsDuplicateFrames(UnprocessableContent):
    """The file gives a frame more than once; `frames` lists them."""

    slug = "corrections-duplicate-frames"
    title = "A frame corrected twice in one file"


# What `formats.decode_corrections` raises, for the routes' `responses=`.
FORMAT_PROBLEMS: tuple[type[ProblemError], ...] = (
    CorrectionsFormatUnknown,
    CorrectionsUnreadable,
    CorrectionsUnmatched,
    CorrectionsUnknownLabels,
    CorrectionsWrongSize,
    CorrectionsDuplicateFrames,
)


# The service's problems: the file's frames against the stored state.


class CorrectionNotFound(NotFound):
    """The frame has no correction."""

    slug = "correction-not-found"
    title = "Correction not found"


class CorrectionsLabelsInvalid(UnprocessableContent):
    """The `labels` mapping is malformed."""

    slug = "corrections-labels-invalid"
    title = "The labels mapping is malformed"


class CorrectionsEmpty(UnprocessableContent):
    """The file corrects no frame."""

    slug = "corrections-empty"
    title = "The file holds no annotated frame"


class SuggestionsNeedSegmentation(UnprocessableContent):
    """Suggestions are read from a segmentation's per-frame doubts."""

    slug = "suggestions-need-segmentation"
    title = "No segmentation to suggest frames from"


class CorrectionsNeedVideo(UnprocessableContent):
    """Corrections are matched to the video's frames: there must be a video."""

    slug = "corrections-need-video"
    title = "The surgery has no video to match corrections to"

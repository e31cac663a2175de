"""Errors the engine raises on bad input. Each message names what was wrong and how to fix it."""

from __future__ import annotations


class SstsError(ValueError):
    """Base class of every input error the engine raises."""


class SurgeryFormatError(SstsError):
    """The surgery description is not valid; `field` is the JSON path of the culprit."""

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"surgery description: {field}: {message}")


class JointLogError(SstsError):
    """The joint log CSV cannot be used with this surgery."""


class VideoError(SstsError):
    """The video cannot be read, or does not match the camera."""


class FrameArchiveError(VideoError):
    """A zip or tar of frames cannot be made into a video; `member` names the entry at fault, if one."""

    def __init__(self, message: str, member: str | None = None) -> None:
        super().__init__(message)
        self.member = member


class FrameArchiveTooLarge(FrameArchiveError):
    """The archive holds more than a limit allows (members, bytes, decoded pixels): a decompression bomb guard."""

    def __init__(self, message: str, limit: int, member: str | None = None, *, unit: str = "bytes") -> None:
        super().__init__(message, member)
        self.limit = limit
        self.unit = unit


class FrameSizeMismatch(FrameArchiveError):
    """A frame of the archive is not of the expected (camera's) size."""


class RenderBackendUnavailable(SstsError):
    """The requested silhouette renderer cannot run on this machine."""


class PretrainedWeightsError(SstsError):
    """The pretrained encoder weights cannot be used (unreadable, missing a key, wrong shape)."""


class TrainingDataError(SstsError):
    """The frames or masks given for training the segmentation network cannot be used."""


class CheckpointError(SstsError):
    """The segmentation checkpoint cannot be written or read back."""

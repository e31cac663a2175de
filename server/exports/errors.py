"""What the export and frame routes refuse, each with a detail that says what to fix."""

import uuid

from ..errors import BadRequest, Conflict


class ExportFormatUnknown(BadRequest):
    """`format` is not one of the export formats (`service.FORMATS`)."""

    slug = "export-format-unknown"
    title = "Unknown export format"


class FrameSelectionInvalid(BadRequest):
    """`frames` is not an `a-b` range or a comma-separated list of 0-based indices inside the video."""

    slug = "frame-selection-invalid"
    title = "Invalid frame selection"


class NoSegmentation(Conflict):
    """The surgery has no segmentation yet: run a segment job first."""

    slug = "no-segmentation"
    title = "The surgery has no segmentation"


class FramesNotSegmented(Conflict):
    """Some selected frames have no mask in the segmentation: segment them first."""

    slug = "frames-not-segmented"
    title = "Frames not segmented"


class VideoMissing(Conflict):
    """The surgery has no video: upload one first."""

    slug = "video-missing"
    title = "The surgery has no video"


def video_missing(surgery_id: uuid.UUID) -> VideoMissing:
    return VideoMissing(f"surgery {surgery_id} has no video: upload one with PUT /v1/surgeries/{surgery_id}/video")

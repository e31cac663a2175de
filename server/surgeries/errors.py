"""What the surgery routes refuse, each with a detail that says what to fix."""

from ..errors import Conflict, NotFound, UnprocessableContent


class SurgeryNotFound(NotFound):
    """No surgery with this id in the token's organisation."""

    slug = "surgery-not-found"
    title = "Surgery not found"


class UploadNotFound(NotFound):
    """The surgery has no upload of this kind."""

    slug = "upload-not-found"
    title = "Upload not found"


class SurgeryDescriptionInvalid(UnprocessableContent):
    """The surgery description does not follow docs/surgery-format.md; `field` names the JSON path."""

    slug = "surgery-description-invalid"
    title = "Invalid surgery description"


class VideoUnreadable(UnprocessableContent):
    """The upload is not a video that decodes to the end (not a video, truncated, corrupt)."""

    slug = "video-unreadable"
    title = "Video cannot be decoded"


class FrameArchiveInvalid(UnprocessableContent):
    """A zip or tar of frames that cannot be made into a video; `member` names the entry at fault, if one."""

    slug = "frame-archive-invalid"
    title = "Frame archive cannot be used"


class VideoDoesNotMatchCamera(UnprocessableContent):
    """The video's frame size is not the surgery camera's."""

    slug = "video-camera-mismatch"
    title = "Video does not match the camera"


class JointLogInvalid(UnprocessableContent):
    """The joint log CSV cannot be used with this surgery's robot description."""

    slug = "joint-log-invalid"
    title = "Invalid joint log"


class JointLogDoesNotCoverVideo(UnprocessableContent):
    """The joint log's time range does not span every frame of the surgery's video."""

    slug = "joint-log-does-not-cover-video"
    title = "Joint log does not cover the video"


class VideoNotCoveredByJointLog(Conflict):
    """The surgery's stored joint log does not span every frame of the new video."""

    slug = "video-not-covered-by-joint-log"
    title = "Stored joint log does not cover the video"


# What a video or a joint log upload is refused for, besides any streamed upload's problems.
VIDEO_PROBLEMS = (VideoUnreadable, FrameArchiveInvalid, VideoDoesNotMatchCamera, VideoNotCoveredByJointLog)
JOINT_LOG_PROBLEMS = (JointLogInvalid, JointLogDoesNotCoverVideo)

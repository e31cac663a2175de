"""What the job routes refuse, each with a detail that says what to fix."""

from ..errors import Conflict, NotFound, UnprocessableContent


class JobNotFound(NotFound):
    """No job with this id in the token's organisation."""

    slug = "job-not-found"
    title = "Job not found"


class JobParamsInvalid(UnprocessableContent):
    """The job's kind or params do not fit; `errors` lists each bad field."""

    slug = "job-params-invalid"
    title = "Invalid job parameters"


class JobInputMissing(Conflict):
    """The surgery lacks what the job needs (a video, a joint log, a calibration, a model): run that first."""

    slug = "job-input-missing"
    title = "The job's input is missing"


class JobAlreadyFinished(Conflict):
    """The job has succeeded, failed or been cancelled already: there is nothing to cancel."""

    slug = "job-already-finished"
    title = "Job already finished"


class FrameNotFound(NotFound):
    """The result has nothing for this frame (0-based)."""

    slug = "frame-not-found"
    title = "Frame not found"

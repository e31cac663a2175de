"""What the calibration routes refuse, each with a detail that says what to do."""

from ..errors import NotFound


class CalibrationNotFound(NotFound):
    """No calibration with this id for the surgery."""

    slug = "calibration-not-found"
    title = "Calibration not found"


class OverviewMissing(NotFound):
    """The calibration has no stored contact sheet (it was saved before contact sheets were kept)."""

    slug = "calibration-overview-missing"
    title = "The calibration has no contact sheet"

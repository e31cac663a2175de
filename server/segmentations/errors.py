"""What the segmentation routes refuse, each with a detail that says what to do."""

from ..errors import NotFound


class SegmentationNotFound(NotFound):
    """No segmentation with this id for the surgery."""

    slug = "segmentation-not-found"
    title = "Segmentation not found"

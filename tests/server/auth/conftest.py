"""The signed-link tests use the export tests' segmented surgery (known masks)."""

from ..exports.conftest import segmented, video_surgery  # noqa: F401 (fixtures)

"""The corrections tests use the export tests' surgery with its video."""

from ..exports.conftest import video_surgery  # noqa: F401 (fixture)

"""`ssts`: calibrate a surgery, train its network, segment its video, or run the demo.

One module per group of commands; each registers its commands on the shared `app`.
"""

from . import _calibrate, _demo, _segment  # noqa: F401  (registers the commands)
from ._app import app, main
from ._inputs import load_calibration_frames

__all__ = ["app", "load_calibration_frames", "main"]

"""SSTS engine: kinematics, rendering, label-free hand-eye calibration (pure: no HTTP, no database).

The public API is small: parse a surgery description and a joint log, read frames, and
calibrate. Submodules hold the parts (`kinematics`, `render`, `grabcut_cost`, `search`,
`synth`, `io`).
"""

from .calibration import (
    CalibrationConfig,
    CalibrationFrame,
    CalibrationProgress,
    CalibrationResult,
    PaperCostConfig,
    calibrate,
)
from .errors import JointLogError, RenderBackendUnavailable, SstsError, SurgeryFormatError, VideoError
from .joints import FrameJoints, JointLog, joints_at_frames, parse_joint_log, require_coverage
from .kinematics import ArmJoints, Backbone, backbone
from .surgery import Arm, Camera, SearchBounds, Surgery, parse_surgery

__all__ = [
    "Arm",
    "ArmJoints",
    "Backbone",
    "CalibrationConfig",
    "CalibrationFrame",
    "CalibrationProgress",
    "CalibrationResult",
    "Camera",
    "FrameJoints",
    "JointLog",
    "JointLogError",
    "PaperCostConfig",
    "RenderBackendUnavailable",
    "SearchBounds",
    "SstsError",
    "Surgery",
    "SurgeryFormatError",
    "VideoError",
    "backbone",
    "calibrate",
    "joints_at_frames",
    "parse_joint_log",
    "parse_surgery",
    "require_coverage",
]

"""Reading what the user points the commands at: frames of a video with their joints, label folders."""

from __future__ import annotations

from pathlib import Path

from .. import io
from ..calibration import CalibrationFrame
from ..errors import SstsError
from ..frames import default_calibration_frames, parse_frame_selection
from ..joints import joints_at_frames, require_coverage
from ..surgery import Surgery


def load_calibration_frames(
    video: Path, joints: Path, surgery: Surgery, frames: str | None
) -> list[CalibrationFrame]:
    """Read the chosen frames and their joints; errors say what to fix."""
    info = io.probe_video(video)
    cam = surgery.camera
    if (info.width, info.height) != (cam.width, cam.height):
        raise SstsError(
            f"{video}: frames are {info.width}x{info.height} but the surgery's camera is "
            f"{cam.width}x{cam.height}; fix camera.width/height or upload the matching video"
        )
    log = io.load_joint_log(joints, surgery)
    indices = (
        parse_frame_selection(frames, info.frame_count)
        if frames
        else default_calibration_frames(info.frame_count)
    )
    fj = joints_at_frames(log, surgery, info.timestamps[indices], indices)
    require_coverage(fj)
    images = io.read_frames(video, indices)
    return [CalibrationFrame(index=i, image=images[i], joints=fj.for_frame(i)) for i in indices]

"""What every calibration method shares: the frames, the pose parametrisation, the labels.

A candidate pose is a 6-vector x = (rotation vector in radians, translation in mm), a
correction in the camera frame about the pivot, applied on the camera side of the guess:
`T_cam_robot(x) = camera_correction(x[:3], x[3:], pivot) @ T_cam_robot_guess`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import NDArray

from ..camera import (
    LensMaps,
    keep_in_view,
    lens_maps,
    mask_to_raw,
    undistort_frame,
    working_camera,
    working_view,
)
from ..errors import SstsError
from ..field_of_view import detect_field_of_view
from ..geometry import camera_correction, transform_points
from ..kinematics import ArmJoints, backbone
from ..render.raster import Tube, rasterize_tubes
from ..surgery import Camera, Surgery

Array = NDArray[np.float64]
Image = NDArray[np.uint8]


@dataclass(frozen=True)
class CalibrationFrame:
    """One frame used for calibration: its 0-based index, the raw RGB image as uploaded
    (H, W, 3) and the joint values of each arm (engine units) at its timestamp."""

    index: int
    image: Image
    joints: tuple[ArmJoints, ...]


class Problem:
    """The frames of one calibration, undistorted once, with their tubes and pivot."""

    def __init__(self, surgery: Surgery, frames: Sequence[CalibrationFrame], bending_samples: int = 16):
        if not frames:
            raise SstsError("calibration needs at least one frame")
        cam = surgery.camera
        for f in frames:
            if f.image.shape != (cam.height, cam.width, 3) or f.image.dtype != np.uint8:
                raise SstsError(
                    f"frame {f.index}: expected an RGB uint8 image of {cam.height}x{cam.width}x3 "
                    f"(the camera's size), got {f.image.dtype} {f.image.shape}"
                )
            if len(f.joints) != len(surgery.arms):
                raise SstsError(
                    f"frame {f.index}: expected joint values for {len(surgery.arms)} arm(s), got {len(f.joints)}"
                )
        # The field of view is part of the camera: given by the description, or found here.
        self.surgery = with_field_of_view(surgery, [f.image for f in frames])
        self.frames = list(frames)
        self.lens: LensMaps | None = lens_maps(cam)
        # The pinhole camera of the (padded) undistorted grid everything is computed on.
        self.camera = working_camera(cam, self.lens)
        # Where that grid shows the scene (None: everywhere); nothing else takes part in a cost.
        self.view = working_view(self.surgery.camera, self.lens)
        self.images = [undistort_frame(f.image, self.lens) for f in frames]
        self.tubes = [self._tubes(f.joints, bending_samples) for f in frames]
        self.T_guess = surgery.T_cam_robot_guess
        bounds = surgery.search_bounds
        self.pivot = np.array(bounds.pivot_mm) if bounds.pivot_mm is not None else self._workspace_centre()
        r = np.radians(bounds.rotation_deg)
        t = bounds.translation_mm
        # The search box: `half_width` about `centre` (the guess, or an anchor found first).
        self.centre = np.zeros(6)
        self.half_width = np.array([r, r, r, t, t, t])
        self.lower = np.array([-r, -r, -r, -t, -t, -t])
        self.upper = -self.lower

    def centre_box_at(self, x: Array) -> None:
        """Move the search box (same size) to be centred at the pose x."""
        self.centre = np.asarray(x, np.float64).copy()
        self.lower = self.centre - self.half_width
        self.upper = self.centre + self.half_width

    def _tubes(self, joints: tuple[ArmJoints, ...], samples: int) -> list[Tube]:
        return [Tube.from_backbone(backbone(a, q, samples)) for a, q in zip(self.surgery.arms, joints, strict=True)]

    def coarse_tubes(self, bending_samples: int) -> list[list[Tube]]:
        return [self._tubes(f.joints, bending_samples) for f in self.frames]

    def _workspace_centre(self) -> Array:
        """Centre of the arms' points in front of the lens under the guess (camera frame)."""
        pts = np.concatenate(
            [transform_points(self.T_guess, t.points) for tubes in self.tubes for t in tubes]
        )
        front = pts[pts[:, 2] > 1.0]
        if len(front) == 0:
            raise SstsError(
                "under the hand-eye guess no arm lies in front of the camera: check hand_eye_guess "
                "(it maps robot-frame points to the camera frame, z forward) or give search_bounds.pivot_mm"
            )
        return np.asarray(front.mean(axis=0))

    def transform(self, x: Array) -> Array:
        return camera_correction(x[:3], x[3:], self.pivot) @ self.T_guess

    @cached_property
    def full_scale_images_bgr(self) -> list[Image]:
        return [cv2.cvtColor(im, cv2.COLOR_RGB2BGR) for im in self.images]

    def render(self, i: int, T_cam_robot: Array, camera: Camera | None = None,
               tubes: Sequence[Tube] | None = None) -> Image:
        return rasterize_tubes(self.tubes[i] if tubes is None else tubes, camera or self.camera, T_cam_robot)

    def labels(self, T_cam_robot: Array) -> dict[int, Image]:
        """0/1 label masks of the frames at `T_cam_robot`, on the raw (uploaded) pixel grid,
        kept to the field of view."""
        camera = self.surgery.camera
        return {
            f.index: keep_in_view(mask_to_raw(self.render(i, T_cam_robot), self.lens), camera)
            for i, f in enumerate(self.frames)
        }


def with_field_of_view(surgery: Surgery, images_rgb: Sequence[Image]) -> Surgery:
    """The surgery with its camera's field of view: the description's, or else the one the
    frames show (None still when they show the scene everywhere)."""
    if surgery.camera.field_of_view is not None:
        return surgery
    found = detect_field_of_view(images_rgb)
    if found is None:
        return surgery
    return replace(surgery, camera=replace(surgery.camera, field_of_view=found))


def resize_image(image: Image, camera: Camera) -> Image:
    return cv2.resize(image, (camera.width, camera.height), interpolation=cv2.INTER_AREA)

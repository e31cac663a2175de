"""Which arm each tool pixel belongs to: the network segments "tool" against background, the
kinematics know where each arm is.

A tool pixel goes to the arm whose projected silhouette (at T*, from the frame's joint
values) lies nearest to it: inside one silhouette that arm, between two the closer one, on
a part the model misses (the tip bent further than the constant-curvature model says) the
arm it hangs off. The silhouettes are drawn on a grid wider than the image, so that an arm
just outside the view still claims the pixels it brings into it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import NDArray

from .camera import LensMaps, lens_maps, working_camera
from .kinematics import ArmJoints, backbone
from .render.raster import Tube, rasterize_tubes
from .surgery import Camera, Surgery

Array = NDArray[np.float64]

# The grid the silhouettes are drawn on reaches this fraction of the image beyond each side.
MARGIN = 0.25
_FAR = np.float32(np.inf)


class ArmLabeller:
    """Splits tool masks of one surgery's frames into per-arm label maps (0 background,
    i + 1 for `surgery.arms[i]`), on the raw (uploaded) pixel grid."""

    def __init__(self, surgery: Surgery, T_cam_robot: Array, margin: float = MARGIN) -> None:
        self.surgery = surgery
        self.T_cam_robot = np.asarray(T_cam_robot, dtype=np.float64)
        self._lens: LensMaps | None = lens_maps(surgery.camera)
        grid = working_camera(surgery.camera, self._lens)
        self._pad_x = math.ceil(margin * grid.width)
        self._pad_y = math.ceil(margin * grid.height)
        self._grid = Camera(
            width=grid.width + 2 * self._pad_x,
            height=grid.height + 2 * self._pad_y,
            fx=grid.fx,
            fy=grid.fy,
            cx=grid.cx + self._pad_x,
            cy=grid.cy + self._pad_y,
        )

    def label(
        self, mask: NDArray[np.generic], joints: Sequence[ArmJoints], *, drop_unreached: bool = False
    ) -> NDArray[np.uint8]:
        """The (H, W) label map of a frame's tool mask (nonzero = tool) at its joint values.

        `drop_unreached`: regions of the mask (8-connected) that overlap no arm's silhouette
        become background. The network segments whatever looks like an instrument; a region no
        arm reaches is another instrument, a highlight or a reflection, not one of the arms
        (a tip bent further than the model says stays: it hangs off a region that overlaps)."""
        cam = self.surgery.camera
        tool = np.asarray(mask) != 0
        if tool.shape != (cam.height, cam.width):
            raise ValueError(f"mask of shape {tool.shape}, expected the camera's ({cam.height}, {cam.width})")
        if len(joints) != len(self.surgery.arms):
            raise ValueError(f"expected joint values for {len(self.surgery.arms)} arm(s), got {len(joints)}")
        labels = np.zeros(tool.shape, np.uint8)
        if not tool.any() or (len(self.surgery.arms) == 1 and not drop_unreached):
            labels[tool] = 1
            return labels
        distances = np.stack([self._distance(arm_index, q) for arm_index, q in enumerate(joints)])
        if drop_unreached:
            tool = _regions_overlapping(tool, np.min(distances, axis=0) == 0)
        nearest = np.argmin(distances, axis=0).astype(np.uint8) + 1
        # No arm anywhere near the view: the first arm takes the pixels (argmin of all-inf is 0).
        labels[tool] = nearest[tool]
        return labels

    def silhouettes(self, joints: Sequence[ArmJoints]) -> list[NDArray[np.bool_]]:
        """Each arm's projected silhouette at its joint values, on the raw (uploaded) pixel grid."""
        if len(joints) != len(self.surgery.arms):
            raise ValueError(f"expected joint values for {len(self.surgery.arms)} arm(s), got {len(joints)}")
        return [np.asarray(self._distance(arm_index, q) < 0.5) for arm_index, q in enumerate(joints)]

    def _distance(self, arm_index: int, joints: ArmJoints) -> NDArray[np.float32]:
        """Distance (in working-grid pixels) of each raw pixel to the arm's silhouette; inf when
        the arm is nowhere on the wide grid."""
        tube = Tube.from_backbone(backbone(self.surgery.arms[arm_index], joints))
        silhouette = rasterize_tubes([tube], self._grid, self.T_cam_robot)
        if not silhouette.any():
            cam = self.surgery.camera
            return np.full((cam.height, cam.width), _FAR, np.float32)
        wide = cv2.distanceTransform((silhouette == 0).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        return self._to_raw(wide)

    def _to_raw(self, wide: NDArray[np.float32]) -> NDArray[np.float32]:
        cam = self.surgery.camera
        if self._lens is None:
            rows = slice(self._pad_y, self._pad_y + cam.height)
            cols = slice(self._pad_x, self._pad_x + cam.width)
            out: NDArray[np.float32] = np.ascontiguousarray(wide[rows, cols])
            return out
        map_x, map_y = self._lens.undistorted_to_raw
        remapped: NDArray[np.float32] = cv2.remap(
            wide, map_x + np.float32(self._pad_x), map_y + np.float32(self._pad_y), cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        return remapped


def _regions_overlapping(mask: NDArray[np.bool_], inside: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The 8-connected regions of `mask` that have a pixel in `inside`."""
    count, regions = cv2.connectedComponents(mask.astype(np.uint8), connectivity=8)
    reached = np.zeros(count, bool)
    reached[regions[mask & inside]] = True
    reached[0] = False  # the background
    kept: NDArray[np.bool_] = reached[regions]
    return kept


def split_labels(labels: NDArray[np.uint8], arm_count: int) -> list[NDArray[np.bool_]]:
    """The per-arm boolean masks of a label map (0 background, i + 1 arm i)."""
    return [labels == i + 1 for i in range(arm_count)]

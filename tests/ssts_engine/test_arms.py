"""Splitting a tool mask into arms: each pixel goes to the arm whose projection is nearest."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from ssts_engine.arms import ArmLabeller, split_labels
from ssts_engine.camera import lens_maps, mask_to_raw, working_camera
from ssts_engine.kinematics import ArmJoints, backbone
from ssts_engine.render.raster import Tube, rasterize_tubes
from ssts_engine.surgery import Surgery, parse_surgery

# Two arms 12 mm apart, 60 mm in front of the lens, both along +z (the camera looks along +z).
T_CAM_ROBOT = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 40], [0, 0, 0, 1]]
JOINTS = (ArmJoints(rotation=0.0, insertion=10.0, bending=0.4), ArmJoints(rotation=np.pi, insertion=8.0, bending=0.3))


def _arm(name: str, x_mm: float) -> dict[str, object]:
    return {
        "name": name,
        "base_pose": [[1, 0, 0, x_mm], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]],
        "diameter_mm": 3.2,
        "bending_length_mm": 16.0,
        "tip_length_mm": 5.0,
        "joints": {"rotation": f"{name}.r", "insertion": f"{name}.i", "bending": f"{name}.b"},
        "units": {"angle": "rad", "length": "mm"},
    }


def _surgery(*arms: dict[str, object], distortion: list[float] | None = None) -> Surgery:
    camera = {"width": 320, "height": 240, "fx": 260, "fy": 260, "cx": 161, "cy": 118,
              "distortion": distortion or [0, 0, 0, 0, 0]}
    return parse_surgery(json.dumps({"name": "t", "camera": camera, "robot": {"arms": list(arms)},
                                     "hand_eye_guess": T_CAM_ROBOT}))


def _silhouettes(surgery: Surgery) -> list[np.ndarray]:
    lens = lens_maps(surgery.camera)
    grid = working_camera(surgery.camera, lens)
    T = np.asarray(T_CAM_ROBOT, dtype=np.float64)
    return [
        mask_to_raw(rasterize_tubes([Tube.from_backbone(backbone(arm, q))], grid, T), lens) != 0
        for arm, q in zip(surgery.arms, JOINTS[: len(surgery.arms)], strict=True)
    ]


@pytest.mark.parametrize("distortion", [None, [-0.3, 0.1, 0.0, 0.0, 0.0]], ids=["pinhole", "barrel"])
def test_pixels_inside_one_projection_go_to_that_arm(distortion: list[float] | None) -> None:
    surgery = _surgery(_arm("left", -6.0), _arm("right", 6.0), distortion=distortion)
    left, right = _silhouettes(surgery)
    assert left.any() and right.any() and not (left & right).any()
    labels = ArmLabeller(surgery, np.asarray(T_CAM_ROBOT, dtype=np.float64)).label(left | right, JOINTS)
    assert labels.shape == left.shape and labels.dtype == np.uint8
    assert (labels[left] == 1).all()
    assert (labels[right] == 2).all()
    assert (labels[~(left | right)] == 0).all()


def test_a_segmented_part_the_model_misses_goes_to_the_arm_it_hangs_off() -> None:
    surgery = _surgery(_arm("left", -6.0), _arm("right", 6.0))
    left, right = _silhouettes(surgery)
    # The network finds a few pixels more around each arm than the kinematic model draws.
    kernel = np.ones((7, 7), np.uint8)
    grown_left = cv2.dilate(left.astype(np.uint8), kernel) != 0
    grown_right = cv2.dilate(right.astype(np.uint8), kernel) != 0
    mask = grown_left | grown_right
    labels = ArmLabeller(surgery, np.asarray(T_CAM_ROBOT, dtype=np.float64)).label(mask, JOINTS)
    only_left = grown_left & ~grown_right
    only_right = grown_right & ~grown_left
    assert (labels[only_left] == 1).all()
    assert (labels[only_right] == 2).all()
    per_arm = split_labels(labels, 2)
    assert np.array_equal(per_arm[0] | per_arm[1], mask)
    assert not (per_arm[0] & per_arm[1]).any()


def test_one_arm_takes_every_tool_pixel() -> None:
    surgery = _surgery(_arm("left", -6.0))
    mask = np.zeros((240, 320), np.uint8)
    mask[10:20, 300:310] = 255  # far from the projection: still the only arm's
    labels = ArmLabeller(surgery, np.asarray(T_CAM_ROBOT, dtype=np.float64)).label(mask, JOINTS[:1])
    assert set(np.unique(labels[mask != 0]).tolist()) == {1}
    assert (labels[mask == 0] == 0).all()


def test_an_arm_just_outside_the_image_still_claims_its_pixels() -> None:
    # The right arm's channel sits far to the side: the arm lies just beyond the image's right edge.
    surgery = _surgery(_arm("left", -6.0), _arm("right", 48.0))
    T = np.asarray(T_CAM_ROBOT, dtype=np.float64)
    left = rasterize_tubes([Tube.from_backbone(backbone(surgery.arms[0], JOINTS[0]))], surgery.camera, T) != 0
    right = rasterize_tubes([Tube.from_backbone(backbone(surgery.arms[1], JOINTS[1]))], surgery.camera, T) != 0
    assert left.any() and not right.any()
    mask = left.copy()
    mask[100:140, 312:320] = True  # the tool entering at the right edge
    labels = ArmLabeller(surgery, T).label(mask, JOINTS)
    assert (labels[100:140, 312:320] == 2).all()
    assert (labels[left] == 1).all()


def test_a_mask_of_another_size_is_refused() -> None:
    surgery = _surgery(_arm("left", -6.0), _arm("right", 6.0))
    labeller = ArmLabeller(surgery, np.asarray(T_CAM_ROBOT, dtype=np.float64))
    with pytest.raises(ValueError, match=r"expected the camera's \(240, 320\)"):
        labeller.label(np.zeros((10, 10), np.uint8), JOINTS)
    with pytest.raises(ValueError, match="expected joint values for 2 arm"):
        labeller.label(np.zeros((240, 320), np.uint8), JOINTS[:1])


@pytest.mark.parametrize("arms", [1, 2])
def test_regions_no_arm_reaches_can_be_dropped(arms: int) -> None:
    surgery = _surgery(_arm("left", -6.0), _arm("right", 6.0)) if arms == 2 else _surgery(_arm("left", -6.0))
    silhouettes = _silhouettes(surgery)
    union = np.logical_or.reduce(silhouettes)
    # Each arm as the network sees it: a little wider than the model, its tip bent further
    # (a part outside the projection, joined to it), and another instrument nowhere near.
    mask = cv2.dilate(union.astype(np.uint8), np.ones((5, 5), np.uint8)) != 0
    ys, xs = np.nonzero(silhouettes[0])
    tip_y, tip_x = ys[np.argmax(xs)], xs.max()
    mask[tip_y - 2:tip_y + 3, tip_x:tip_x + 12] = True
    other = np.zeros_like(mask)
    other[200:230, 10:60] = True
    assert not (other & cv2.dilate(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)).any()
    labeller = ArmLabeller(surgery, np.asarray(T_CAM_ROBOT, dtype=np.float64))
    joints = JOINTS[:arms]
    kept = labeller.label(mask | other, joints, drop_unreached=True)
    assert np.array_equal(kept != 0, mask)  # the bent tip stays, the other instrument goes
    assert (labeller.label(mask | other, joints)[other] != 0).all()  # by default every region stays
    assert not labeller.label(other, joints, drop_unreached=True).any()


@pytest.mark.parametrize("distortion", [None, [-0.3, 0.1, 0.0, 0.0, 0.0]], ids=["pinhole", "barrel"])
def test_silhouettes_are_each_arms_projection_on_the_raw_grid(distortion: list[float] | None) -> None:
    surgery = _surgery(_arm("left", -6.0), _arm("right", 6.0), distortion=distortion)
    expected = _silhouettes(surgery)
    found = ArmLabeller(surgery, np.asarray(T_CAM_ROBOT, dtype=np.float64)).silhouettes(JOINTS)
    assert len(found) == 2
    for got, want in zip(found, expected, strict=True):
        iou = (got & want).sum() / (got | want).sum()
        assert iou > 0.97

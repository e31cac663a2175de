"""The field of view: described (circle, polygon) or found from the frames without labels."""

import numpy as np
import pytest

from ssts_engine.field_of_view import FieldOfView, detect_field_of_view, field_of_view_from_dict, recorded_view
from ssts_engine.synth import SyntheticSurgery, generate, preset


def frames_of(surgery: SyntheticSurgery, count: int = 20) -> list[np.ndarray]:
    return [surgery.render(i).rgb for i in range(0, 3 * count, 3)]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "seed"), [("wide_angle", 0), ("dark_tools", 1), ("colon_stained", 0)])
def test_the_image_circle_is_found_from_the_frames(name: str, seed: int) -> None:
    surgery = generate(preset(name, seed=seed, frame_count=60))  # type: ignore[arg-type]
    assert surgery.fov.shape != "frame"  # the preset has a border to find
    found = detect_field_of_view(frames_of(surgery))
    assert found is not None and found.source == "detected"
    truth = surgery.field_of_view.astype(bool)
    height, width = truth.shape
    mask = found.mask(width, height)
    # What the detection gets wrong is a ring of a pixel or two along the soft edge.
    assert np.count_nonzero(truth & ~mask) <= 0.001 * np.count_nonzero(truth)
    assert np.count_nonzero(mask & truth) / np.count_nonzero(mask | truth) >= 0.97


@pytest.mark.parametrize("name", ["phantom", "invivo"])
def test_frames_that_show_the_scene_everywhere_have_no_field_of_view(name: str) -> None:
    surgery = generate(preset(name, seed=0, frame_count=60))  # type: ignore[arg-type]
    assert detect_field_of_view(frames_of(surgery)) is None


def test_too_few_frames_to_tell_find_nothing() -> None:
    surgery = generate(preset("wide_angle", seed=0, frame_count=10))
    assert detect_field_of_view(frames_of(surgery, 2)) is None


def test_a_circle_and_a_polygon_hold_the_pixels_whose_centre_is_inside() -> None:
    circle = FieldOfView("circle", centre_px=(10.0, 8.0), radius_px=5.0)
    mask = circle.mask(24, 16)
    assert mask[8, 10] and mask[8, 15] and not mask[8, 16] and mask[3, 10] and not mask[2, 10]
    assert mask.sum() == sum((x - 10) ** 2 + (y - 8) ** 2 <= 25 for y in range(16) for x in range(24))
    square = FieldOfView("polygon", points_px=((2.0, 2.0), (9.0, 2.0), (9.0, 9.0), (2.0, 9.0)))
    filled = square.mask(12, 12)
    assert filled[2:10, 2:10].all() and filled.sum() == 64


def test_a_field_of_view_scales_with_its_frame_and_reads_back() -> None:
    circle = FieldOfView("circle", centre_px=(99.5, 49.5), radius_px=40.0, source="detected")
    half = circle.scaled(0.5, 0.5)
    assert half.centre_px == (49.5, 24.5) and half.radius_px == 20.0
    assert field_of_view_from_dict(circle.to_dict()) == circle
    polygon = FieldOfView("polygon", points_px=((0.0, 0.0), (10.0, 0.0), (5.0, 8.0)))
    assert field_of_view_from_dict(polygon.to_dict()) == polygon


def test_a_calibrations_recorded_view_lies_on_the_frames_grid() -> None:
    image = np.zeros((30, 40, 3), np.uint8)
    assert recorded_view({"T_cam_robot": []}, image) is None
    doc = FieldOfView("circle", centre_px=(20.0, 15.0), radius_px=10.0).to_dict()
    view = recorded_view({"field_of_view": doc}, image)
    assert view is not None and view.shape == (30, 40) and view[15, 20] and not view[0, 0]

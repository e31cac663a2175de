"""The field of view in calibration: labels never cover what the frames do not show, and a
pose nearer the lens, whose thicker silhouette covers a black border or a dark corner, does
not beat the truth."""

import numpy as np
import pytest

from ssts_engine.calibration import CalibrationConfig, Problem
from ssts_engine.calibration._maps import SampledMapScore, greyness_map
from ssts_engine.calibration._paper import PaperCost
from ssts_engine.calibration._problem import resize_image
from ssts_engine.camera import resized_view
from ssts_engine.geometry import camera_correction

from .conftest import Case, make_case

pytestmark = pytest.mark.slow  # renders and scores generated surgeries


@pytest.fixture(scope="module", params=["dark_tools", "colon_stained"])
def optics_case(request: pytest.FixtureRequest) -> Case:
    """An image circle with black beyond it (dark_tools), heavy vignetting under one
    (colon_stained); every other calibration frame."""
    case = make_case(request.param)
    frames = case.frames[::2]
    return Case(case.synth, frames, {f.index: case.truth[f.index] for f in frames})


def nearer(case: Case, mm: float) -> np.ndarray:
    """The true pose moved `mm` towards the lens (camera frame): thicker in the image."""
    shift = camera_correction(np.zeros(3), np.array([0.0, 0.0, -mm]), case.synth.pivot_cam)
    return np.asarray(shift @ case.synth.T_cam_robot_true)


def test_the_field_of_view_is_found_and_the_labels_keep_to_it(optics_case: Case) -> None:
    problem = Problem(optics_case.synth.surgery, optics_case.frames)
    fov = problem.surgery.camera.field_of_view
    assert fov is not None and fov.source == "detected"
    camera = problem.surgery.camera
    inside = fov.mask(camera.width, camera.height)
    for T in (optics_case.synth.T_cam_robot_true, nearer(optics_case, 15.0)):
        for index, label in problem.labels(T).items():
            assert not np.any(label[~inside]), index
    # Even a field of view found from the frames keeps the labels off what shows nothing (under
    # a tenth of the light; the stop's edge is soft, up to a hundred pixels on colon_stained).
    black = optics_case.synth.fov.transmission() < 0.1
    labels = problem.labels(optics_case.synth.T_cam_robot_true)
    on_black = sum(int(np.count_nonzero(label[black])) for label in labels.values())
    assert on_black <= 0.005 * sum(int(np.count_nonzero(label)) for label in labels.values())


def test_a_nearer_thicker_pose_does_not_beat_the_truth(optics_case: Case) -> None:
    problem = Problem(optics_case.synth.surgery, optics_case.frames)
    config = CalibrationConfig()
    camera = problem.camera.scaled(config.maps.fine_scale)
    view = resized_view(problem.view, camera)
    maps = [greyness_map(resize_image(im, camera), view) for im in problem.images]
    edge_px = config.maps.edge_px * config.maps.fine_scale
    edge = SampledMapScore(maps, camera, problem.tubes, 8, edge_px=edge_px, view=view)
    region = SampledMapScore(maps, camera, problem.tubes, 8, view=view)
    judge = PaperCost(problem, config.judge.cost, 2)
    try:
        true_T = optics_case.synth.T_cam_robot_true
        at_truth = (edge(true_T), region(true_T), float(np.mean(judge.frame_scores(true_T))))
        for mm in (5.0, 10.0, 15.0):
            T = nearer(optics_case, mm)
            scores = (edge(T), region(T), float(np.mean(judge.frame_scores(T))))
            for name, truth_score, score in zip(("edge", "region", "judge F'1"), at_truth, scores, strict=True):
                assert truth_score > score, (name, mm, truth_score, score)
    finally:
        judge.close()

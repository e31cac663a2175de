import cv2
import numpy as np
import pytest

from ssts_engine.errors import SstsError
from ssts_engine.grabcut_cost import GrabCutSettings
from ssts_engine.segmentation import grabcut_baseline, grabcut_labels
from ssts_engine.synth import generate, preset

from .scenes import SHAPE, bar, tool_image

_bar = bar
_image = tool_image


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(bool), b.astype(bool)
    return np.count_nonzero(a & b) / np.count_nonzero(a | b)


@pytest.mark.parametrize(
    "seed",
    [_bar(rows=(56, 76)), _bar(rows=(55, 65), cols=(30, 150))],
    ids=["shifted", "too-thin"],
)
def test_grabcut_recovers_the_tool_from_an_imperfect_projection(seed):
    image = _image(np.random.default_rng(0))
    mask = grabcut_baseline(image, seed)
    assert mask.shape == SHAPE and mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 1}
    assert _iou(seed, _bar()) < 0.7
    assert _iou(mask, _bar()) > 0.8
    assert _iou(mask, _bar()) > _iou(seed, _bar()) + 0.2


def test_projection_off_the_tool_gives_no_tool():
    # The paper's failure case: with the projection beside the tool GrabCut cannot find it.
    image = _image(np.random.default_rng(1))
    mask = grabcut_baseline(image, _bar(rows=(90, 110)))
    assert _iou(mask, _bar()) < 0.1


def test_matches_opencv_grabcut_seeded_by_hand():
    # Second implementation: the paper's four classes built by hand, OpenCV's GrabCut, 5 iterations.
    image = _image(np.random.default_rng(2))
    seed = _bar(rows=(56, 76))
    gc_mask = np.full(SHAPE, cv2.GC_BGD, np.uint8)
    gc_mask[cv2.dilate(seed, np.ones((24, 24), np.uint8)).astype(bool)] = cv2.GC_PR_BGD
    gc_mask[seed.astype(bool)] = cv2.GC_PR_FGD
    gc_mask[cv2.erode(seed, np.ones((7, 7), np.uint8), borderValue=0).astype(bool)] = cv2.GC_FGD
    models = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.grabCut(cv2.cvtColor(image, cv2.COLOR_RGB2BGR), gc_mask, None, *models, 5, cv2.GC_INIT_WITH_MASK)
    expected = np.isin(gc_mask, (cv2.GC_FGD, cv2.GC_PR_FGD)).astype(np.uint8)
    assert np.array_equal(grabcut_baseline(image, seed), expected)


def test_reduced_resolution_and_crop_keep_the_answer():
    image = _image(np.random.default_rng(3))
    seed = _bar(rows=(56, 76))
    half = grabcut_baseline(image, seed, scale=0.5)
    cropped = grabcut_baseline(image, seed, GrabCutSettings(crop_margin_px=24))
    assert half.shape == SHAPE
    assert _iou(half, _bar()) > 0.8 and _iou(cropped, _bar()) > 0.8


def test_empty_and_full_projections_do_not_crash():
    image = _image(np.random.default_rng(4))
    empty = grabcut_baseline(image, np.zeros(SHAPE, np.uint8))
    assert empty.shape == SHAPE and not empty.any()
    assert not grabcut_baseline(image, np.zeros(SHAPE, np.uint8), scale=0.5).any()
    assert grabcut_baseline(image, np.ones(SHAPE, np.uint8)).all()


def test_grabcut_baseline_is_deterministic():
    image = _image(np.random.default_rng(5))
    seed = _bar(rows=(55, 65), cols=(30, 150))
    assert np.array_equal(grabcut_baseline(image, seed), grabcut_baseline(image, seed))


@pytest.mark.slow
def test_grabcut_labels_are_each_frames_seeded_baseline_whatever_the_order():
    # Generated frames with a projection too wide for the tool: there, unlike on the bar,
    # GrabCut's answer depends on its random colour-model start.
    surgery = generate(preset("phantom", seed=0, frame_count=8))
    drawn = [surgery.frame(i) for i in (1, 5)]
    images = [image for image, _ in drawn]
    projections = [cv2.dilate(truth.astype(np.uint8), np.ones((9, 9), np.uint8)) for _, truth in drawn]
    labels = grabcut_labels(images, projections)
    for image, projection, label in zip(images, projections, labels, strict=True):
        cv2.setRNGSeed(12345)  # whatever ran before on this thread does not matter
        assert np.array_equal(label, grabcut_baseline(image, projection))
    backwards = grabcut_labels(images[::-1], projections[::-1])
    assert all(np.array_equal(a, b) for a, b in zip(backwards, labels[::-1], strict=True))
    other = grabcut_labels(images, projections, seed=1)
    assert any(not np.array_equal(a, b) for a, b in zip(other, labels, strict=True))


@pytest.mark.parametrize(
    ("image", "projection", "match"),
    [
        (np.zeros(SHAPE, np.uint8), np.zeros(SHAPE, np.uint8), "RGB uint8"),
        (np.zeros((*SHAPE, 3), np.uint8), np.zeros((60, 80), np.uint8), r"expected shape \(120, 160\)"),
        (np.zeros((*SHAPE, 3), np.uint8), np.full(SHAPE, 255, np.uint8), "mask > 0"),
        (np.zeros((*SHAPE, 3), np.uint8), np.zeros(SHAPE, np.float32), "bool or integer"),
    ],
)
def test_bad_inputs_say_what_is_wrong(image, projection, match):
    with pytest.raises(SstsError, match=match):
        grabcut_baseline(image, projection)


def test_bad_scale_is_refused():
    with pytest.raises(SstsError, match="scale"):
        grabcut_baseline(np.zeros((*SHAPE, 3), np.uint8), _bar(), scale=0.0)

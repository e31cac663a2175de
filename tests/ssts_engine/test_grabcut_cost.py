import cv2
import numpy as np
import pytest

from ssts_engine.grabcut_cost import GrabCutSettings, f1_prime, grabcut_score, scaled_kernel, trimap
from ssts_engine.synth import generate, preset


def _bar(shape=(120, 160), rows=(50, 70), cols=(20, 140)) -> np.ndarray:
    m = np.zeros(shape, np.uint8)
    m[rows[0]:rows[1], cols[0]:cols[1]] = 1
    return m


def test_trimap_classes_follow_the_paper_kernels():
    projection = _bar()
    tri = trimap(projection)
    # 7x7 erosion: 3 pixels peel off each side of the 20-row bar.
    assert np.array_equal(tri[53:67, 23:137] == cv2.GC_FGD, np.ones((14, 114), bool))
    assert np.all(tri[projection == 0] != cv2.GC_FGD)
    assert tri[50, 80] == cv2.GC_PR_FGD
    # 24x24 dilation, anchored at (12, 12): 11 rows above the bar and 12 below, 23 in all.
    assert tri[39, 80] == cv2.GC_PR_BGD and tri[38, 80] == cv2.GC_BGD
    assert tri[81, 80] == cv2.GC_PR_BGD and tri[82, 80] == cv2.GC_BGD


def test_scaled_kernels_keep_the_same_scene_extent():
    assert scaled_kernel(24, 0.5) == 12
    assert scaled_kernel(7, 0.25) == 2
    assert scaled_kernel(7, 0.05) == 1


def test_f1_prime_against_hand_count():
    y = np.zeros((10, 10), np.uint8)
    y[2:6, 2:6] = 1  # 16 px
    h = np.zeros_like(y)
    h[3:7, 2:6] = 1  # 12 overlap, 4 false positive, 4 false negative
    considered = np.ones((10, 10), bool)
    iou = 12 / 20
    spc = (100 - 20) / (100 - 20 + 4)
    assert f1_prime(y, h, considered) == pytest.approx(2 * iou * spc / (iou + spc))


def test_f1_prime_ignores_sure_background():
    y = np.zeros((10, 10), np.uint8)
    y[2:6, 2:6] = 1
    h = y.copy()
    h[9, 9] = 1  # a false positive outside the considered region
    considered = np.zeros((10, 10), bool)
    considered[0:8, 0:8] = True
    assert f1_prime(y, h, considered) == pytest.approx(1.0)


def _scene(rng: np.random.Generator) -> np.ndarray:
    image = np.empty((120, 160, 3), np.uint8)
    image[:] = (40, 40, 170)  # reddish tissue in BGR
    image = np.clip(image + rng.normal(0, 6, image.shape), 0, 255).astype(np.uint8)
    image[_bar().astype(bool)] = (150, 150, 150)  # grey tool
    return image


def test_score_is_high_on_the_tool_and_low_beside_it():
    image = _scene(np.random.default_rng(0))
    on_tool = grabcut_score(image, _bar()).score
    beside = grabcut_score(image, _bar(rows=(80, 100))).score
    assert on_tool > 0.9
    assert beside < on_tool - 0.3


def test_empty_or_outside_projection_scores_zero():
    image = _scene(np.random.default_rng(0))
    result = grabcut_score(image, np.zeros((120, 160), np.uint8))
    assert result.score == 0.0 and not result.segmentation.any()
    full = np.ones((120, 160), np.uint8)  # nothing left to be background
    assert grabcut_score(image, full).score == 0.0


def test_cropping_keeps_the_answer_on_a_clear_scene():
    image = _scene(np.random.default_rng(1))
    full = grabcut_score(image, _bar()).score
    cropped = grabcut_score(image, _bar(), GrabCutSettings(crop_margin_px=24)).score
    assert cropped == pytest.approx(full, abs=0.05)


def test_reduced_resolution_scores_like_full_resolution():
    image = _scene(np.random.default_rng(2))
    half = cv2.resize(image, (80, 60), interpolation=cv2.INTER_AREA)
    proj = cv2.resize(_bar(), (80, 60), interpolation=cv2.INTER_NEAREST)
    assert grabcut_score(half, proj, scale=0.5).score == pytest.approx(grabcut_score(image, _bar()).score, abs=0.05)


@pytest.mark.slow
def test_a_frames_score_does_not_depend_on_what_ran_before_on_its_thread():
    # A projection wider than the tool on a generated frame: there GrabCut's answer
    # depends on where its random colour-model start lands.
    surgery = generate(preset("phantom", seed=0, frame_count=8))
    image_rgb, truth = surgery.frame(5)
    image = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR)
    projection = cv2.dilate(truth.astype(np.uint8), np.ones((9, 9), np.uint8))
    first = grabcut_score(image, projection)
    cv2.setRNGSeed(12345)  # what another frame or library left on this thread
    cv2.randu(np.empty(1000, np.float32), 0, 1)
    again = grabcut_score(image, projection)
    assert again.score == first.score
    assert np.array_equal(again.segmentation, first.segmentation)
    seeds = [grabcut_score(image, projection, GrabCutSettings(rng_seed=s)) for s in range(1, 4)]
    assert any(not np.array_equal(s.segmentation, first.segmentation) for s in seeds), "the seed must matter here"

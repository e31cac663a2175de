import numpy as np
import pytest

from ssts_engine.errors import SstsError
from ssts_engine.segmentation import CrfConfig, dense_crf, refine_probability

from .scenes import SHAPE, bar, tool_image


def _bar(rows: tuple[int, int] = (50, 70), cols: tuple[int, int] = (25, 160)) -> np.ndarray:
    return bar(rows, cols)


def _image(rng: np.random.Generator) -> np.ndarray:
    return tool_image(rng, _bar())


def _noisy_probability(rng: np.random.Generator) -> np.ndarray:
    """The bar's probability, weakly informative: 0.65 on the tool, 0.35 off it, plus noise."""
    p = 0.35 + 0.3 * _bar() + rng.normal(0, 0.25, SHAPE)
    return np.clip(p, 0, 1).astype(np.float32)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a.astype(bool), b.astype(bool)
    return np.count_nonzero(a & b) / np.count_nonzero(a | b)


def test_crf_cleans_a_noisy_map_along_the_colour_edge():
    rng = np.random.default_rng(0)
    image, p = _image(rng), _noisy_probability(rng)
    mask = dense_crf(image, p)
    assert mask.shape == SHAPE and mask.dtype == np.uint8 and set(np.unique(mask)) <= {0, 1}
    thresholded = _iou(p > 0.5, _bar())
    assert thresholded < 0.6
    assert _iou(mask, _bar()) > 0.95


def test_crf_snaps_a_too_wide_blob_to_the_tool():
    rng = np.random.default_rng(1)
    image = _image(rng)
    # The network is unsure on a band twice as wide as the tool.
    p = np.where(_bar(rows=(40, 80)).astype(bool), 0.6, 0.1).astype(np.float32)
    mask = dense_crf(image, p)
    assert _iou(p > 0.5, _bar()) == pytest.approx(0.5)
    assert _iou(mask, _bar()) > 0.9


def test_without_pairwise_terms_the_marginal_is_the_input():
    # Mean field with the unary alone is softmax(-unary): the clipped probability itself.
    rng = np.random.default_rng(2)
    image, p = _image(rng), _noisy_probability(rng)
    config = CrfConfig(gaussian_compat=0.0, bilateral_compat=0.0, clip=1e-3)
    q = refine_probability(image, p, config)
    np.testing.assert_allclose(q, np.clip(p, 1e-3, 1 - 1e-3), atol=1e-5)


def test_certain_probabilities_stay_finite_and_unchanged():
    image = _image(np.random.default_rng(3))
    p = _bar().astype(np.float32)  # exactly 0 and 1: -log must be clipped
    q = refine_probability(image, p)
    assert np.isfinite(q).all() and q.dtype == np.float32 and q.shape == SHAPE
    assert np.array_equal(dense_crf(image, p), _bar())


def test_reduced_resolution_returns_the_full_grid():
    rng = np.random.default_rng(4)
    image, p = _image(rng), _noisy_probability(rng)
    mask = dense_crf(image, p, CrfConfig(scale=0.5))
    assert mask.shape == SHAPE
    assert _iou(mask, _bar()) > 0.9


def test_crf_is_deterministic():
    rng = np.random.default_rng(5)
    image, p = _image(rng), _noisy_probability(rng)
    assert np.array_equal(refine_probability(image, p), refine_probability(image, p))


@pytest.mark.parametrize(
    ("image", "probability", "match"),
    [
        (np.zeros((*SHAPE, 3), np.float32), np.zeros(SHAPE, np.float32), "RGB uint8"),
        (np.zeros(SHAPE, np.uint8), np.zeros(SHAPE, np.float32), "RGB uint8"),
        (np.zeros((*SHAPE, 3), np.uint8), np.zeros((60, 80), np.float32), r"expected shape \(120, 160\)"),
        (np.zeros((*SHAPE, 3), np.uint8), np.zeros((*SHAPE, 2), np.float32), "2-D"),
        (np.zeros((*SHAPE, 3), np.uint8), np.zeros(SHAPE, np.uint8), "floating"),
        (np.zeros((*SHAPE, 3), np.uint8), np.full(SHAPE, 2.0, np.float32), r"\[0, 1\]"),
        (np.zeros((*SHAPE, 3), np.uint8), np.full(SHAPE, np.nan, np.float32), r"\[0, 1\]"),
    ],
)
def test_bad_inputs_say_what_is_wrong(image, probability, match):
    with pytest.raises(SstsError, match=match):
        dense_crf(image, probability)


@pytest.mark.parametrize(
    "kwargs", [{"scale": 0.0}, {"scale": 1.5}, {"iterations": 0}, {"bilateral_srgb": 0.0}, {"clip": 0.0}]
)
def test_bad_configs_are_refused(kwargs):
    with pytest.raises(SstsError):
        CrfConfig(**kwargs)

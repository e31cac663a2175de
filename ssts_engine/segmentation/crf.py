"""Dense-CRF post-processing of the network's tool probability (paper Fig. 1, "CRF").

A fully connected CRF (Kraehenbuehl & Koltun, NIPS 2011) over two labels, background and
tool: the unary term is -log of the network's probability, the pairwise terms are a
Gaussian smoothness kernel on pixel position and a bilateral appearance kernel on position
and RGB colour, so that the mask snaps to colour edges. Inference is the mean-field
approximation of `pydensecrf` (package `pydensecrf2`).

Kernel widths are given in full-resolution pixels. With `scale` < 1 the CRF runs on the
image reduced by `scale` (the widths shrink with it, so they cover the same part of the
scene) and the refined probability is resized back, which makes it several times faster.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from pydensecrf.densecrf import DenseCRF2D
from pydensecrf.utils import unary_from_softmax

from .._checks import check_image, check_probability, check_same_grid, check_scale, reduced_size, shrink
from ..errors import SstsError

Mask = NDArray[np.uint8]
Probability = NDArray[np.float32]


@dataclass(frozen=True)
class CrfConfig:
    """Kernels and inference of the dense CRF.

    The defaults are the reference values of the pydensecrf and DeepLab examples, which
    suit tools a few tens of pixels wide on a 760x570 endoscopic frame: a 3-pixel Gaussian
    with weight 3 removes speckle; an 80-pixel, 13-level bilateral kernel with weight 10
    pulls pixels of similar colour within about a tool's width to the same label.

    Attributes:
        gaussian_sxy: Width of the smoothness kernel, full-resolution pixels.
        gaussian_compat: Weight of the smoothness kernel (Potts compatibility).
        bilateral_sxy: Spatial width of the appearance kernel, full-resolution pixels.
        bilateral_srgb: Colour width of the appearance kernel, in 0-255 levels.
        bilateral_compat: Weight of the appearance kernel.
        iterations: Mean-field iterations.
        scale: Resolution the CRF runs at, relative to the input (1 = full resolution).
        clip: Probabilities are clipped to [clip, 1 - clip] so that -log stays finite.
    """

    gaussian_sxy: float = 3.0
    gaussian_compat: float = 3.0
    bilateral_sxy: float = 80.0
    bilateral_srgb: float = 13.0
    bilateral_compat: float = 10.0
    iterations: int = 5
    scale: float = 1.0
    clip: float = 1e-5

    def __post_init__(self) -> None:
        check_scale(self.scale)
        if self.iterations < 1:
            raise SstsError(f"CrfConfig.iterations must be at least 1, got {self.iterations}")
        if min(self.gaussian_sxy, self.bilateral_sxy, self.bilateral_srgb) <= 0:
            raise SstsError("CrfConfig kernel widths (gaussian_sxy, bilateral_sxy, bilateral_srgb) must be positive")
        if min(self.gaussian_compat, self.bilateral_compat) < 0:
            raise SstsError("CrfConfig kernel weights (gaussian_compat, bilateral_compat) must not be negative")
        if not 0 < self.clip < 0.5:
            raise SstsError(f"CrfConfig.clip must be in (0, 0.5), got {self.clip}")


def refine_probability(
    image_rgb: NDArray[np.uint8], probability: NDArray[np.floating], config: CrfConfig = CrfConfig()
) -> Probability:
    """The CRF's marginal tool probability (H, W) float32, given the frame (H, W, 3) uint8 RGB
    and the network's tool probability (H, W) in [0, 1]."""
    check_image(image_rgb)
    check_probability(probability)
    check_same_grid(probability, image_rgb.shape[:2], "probability", "image")
    size = reduced_size(probability.shape, config.scale)
    image = np.ascontiguousarray(shrink(image_rgb, size))
    p_tool = np.clip(shrink(probability.astype(np.float32), size), config.clip, 1.0 - config.clip)
    width, height = size
    crf = DenseCRF2D(width, height, 2)
    crf.setUnaryEnergy(np.ascontiguousarray(unary_from_softmax(np.stack([1.0 - p_tool, p_tool]), clip=None)))
    s = config.scale
    crf.addPairwiseGaussian(sxy=config.gaussian_sxy * s, compat=config.gaussian_compat)
    crf.addPairwiseBilateral(
        sxy=config.bilateral_sxy * s, srgb=config.bilateral_srgb, rgbim=image, compat=config.bilateral_compat
    )
    q_tool = np.asarray(crf.inference(config.iterations), np.float32)[1].reshape(height, width)
    if q_tool.shape != probability.shape:
        q_tool = cv2.resize(q_tool, (probability.shape[1], probability.shape[0]), interpolation=cv2.INTER_LINEAR)
    return np.clip(q_tool, 0.0, 1.0)


def dense_crf(image_rgb: NDArray[np.uint8], probability: NDArray[np.floating], config: CrfConfig = CrfConfig()) -> Mask:
    """The CRF's 0/1 tool mask (H, W) uint8: tool where its marginal exceeds 0.5 (the argmax of
    two labels, ties to background). Arguments as in `refine_probability`."""
    return (refine_probability(image_rgb, probability, config) > 0.5).astype(np.uint8)

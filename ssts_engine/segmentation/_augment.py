"""The paper's data augmentation, drawn anew each epoch: hue, saturation, contrast, flips and crops.

Geometric changes (crop, then resize back, then flips) hit image and mask alike; colour
changes only the image. Parameters come from a seeded CPU generator, so a run is the same
on every device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as nnf
from torch import Tensor

from ..errors import SstsError

# RGB <-> YIQ (NTSC): a hue change is a rotation of the (I, Q) chroma plane.
_RGB_TO_YIQ = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
_YIQ_TO_RGB = torch.linalg.inv(_RGB_TO_YIQ)
_LUMA = torch.tensor([0.299, 0.587, 0.114])


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges of the augmentation. Defaults are the paper's: hue within ±1% of the colour
    circle, saturation and contrast within ±20%, up-down and left-right flips (each with
    probability 1/2), and random square crops whose side is `crop_min`..1 of the input,
    resized back to the input size."""

    hue: float = 0.01
    saturation: float = 0.2
    contrast: float = 0.2
    vertical_flip: bool = True
    horizontal_flip: bool = True
    crop_min: float = 0.8

    def __post_init__(self) -> None:
        if not 0 <= self.hue <= 0.5:
            raise SstsError(f"augment.hue must be in [0, 0.5] (a fraction of the colour circle), got {self.hue}")
        for name in ("saturation", "contrast"):
            value = getattr(self, name)
            if not 0 <= value < 1:
                raise SstsError(f"augment.{name} must be in [0, 1) (0.2 is ±20%), got {value}")
        if not 0 < self.crop_min <= 1:
            raise SstsError(f"augment.crop_min must be in (0, 1] (1 disables cropping), got {self.crop_min}")


@dataclass(frozen=True, eq=False)
class AugmentParams:
    """Per-sample draws for a batch of n: hue turns (n,), saturation and contrast factors
    (n,), flips (n,) bool, and crops (n, 3) as (top, left, side) in pixels."""

    hue: Tensor
    saturation: Tensor
    contrast: Tensor
    vertical_flip: Tensor
    horizontal_flip: Tensor
    crop: Tensor


def sample_params(n: int, size: int, config: AugmentConfig, generator: torch.Generator) -> AugmentParams:
    """Draw the augmentation of n square samples of side `size`."""

    def uniform(half_width: float) -> Tensor:
        return (torch.rand(n, generator=generator, dtype=torch.float64) * 2.0 - 1.0) * half_width

    def coin(enabled: bool) -> Tensor:
        heads = torch.rand(n, generator=generator) < 0.5
        return heads & enabled

    hue = uniform(config.hue)
    saturation = 1.0 + uniform(config.saturation)
    contrast = 1.0 + uniform(config.contrast)
    vertical, horizontal = coin(config.vertical_flip), coin(config.horizontal_flip)
    fraction = config.crop_min + (1.0 - config.crop_min) * torch.rand(n, generator=generator, dtype=torch.float64)
    side = torch.clamp(torch.round(fraction * size), 1, size).long()
    top = (torch.rand(n, generator=generator, dtype=torch.float64) * (size - side + 1)).floor().long()
    left = (torch.rand(n, generator=generator, dtype=torch.float64) * (size - side + 1)).floor().long()
    crop = torch.stack([top, left, side], dim=1)
    return AugmentParams(hue, saturation, contrast, vertical, horizontal, crop)


def apply(images: Tensor, masks: Tensor, params: AugmentParams) -> tuple[Tensor, Tensor]:
    """Augment (n, 3, h, w) images in 0..1 and their (n, 1, h, w) masks with `params`."""
    height, width = images.shape[-2:]
    out_images, out_masks = [], []
    for i in range(images.shape[0]):
        top, left, side = (int(v) for v in params.crop[i])
        image = images[i : i + 1, :, top : top + side, left : left + side]
        mask = masks[i : i + 1, :, top : top + side, left : left + side]
        if (side, side) != (height, width):
            image = nnf.interpolate(image, size=(height, width), mode="bilinear", align_corners=False)
            mask = nnf.interpolate(mask, size=(height, width), mode="bilinear", align_corners=False)
        dims = [d for d, flip in ((2, params.vertical_flip[i]), (3, params.horizontal_flip[i])) if flip]
        if dims:
            image, mask = torch.flip(image, dims), torch.flip(mask, dims)
        out_images.append(image)
        out_masks.append(mask)
    image_batch = _colour(torch.cat(out_images), params)
    return image_batch, torch.cat(out_masks)


def augment(images: Tensor, masks: Tensor, config: AugmentConfig, generator: torch.Generator) -> tuple[Tensor, Tensor]:
    """Draw and apply one augmentation per sample of a square batch."""
    return apply(images, masks, sample_params(images.shape[0], images.shape[-1], config, generator))


def _colour(images: Tensor, params: AugmentParams) -> Tensor:
    """Hue rotation, then saturation and contrast as blends with grey (torchvision's definitions)."""
    dtype, device = images.dtype, images.device
    n = images.shape[0]
    angle = params.hue * (2.0 * math.pi)
    cos, sin = torch.cos(angle), torch.sin(angle)
    rotation = torch.zeros(n, 3, 3, dtype=torch.float64)
    rotation[:, 0, 0] = 1.0
    rotation[:, 1, 1], rotation[:, 1, 2] = cos, -sin
    rotation[:, 2, 1], rotation[:, 2, 2] = sin, cos
    matrix = (_YIQ_TO_RGB.double() @ rotation @ _RGB_TO_YIQ.double()).to(device=device, dtype=dtype)
    images = torch.einsum("nij,njhw->nihw", matrix, images)
    luma = _LUMA.to(device=device, dtype=dtype).view(1, 3, 1, 1)

    saturation = params.saturation.to(device=device, dtype=dtype).view(n, 1, 1, 1)
    grey = (images * luma).sum(dim=1, keepdim=True)
    images = grey + saturation * (images - grey)

    contrast = params.contrast.to(device=device, dtype=dtype).view(n, 1, 1, 1)
    mean = (images * luma).sum(dim=1, keepdim=True).mean(dim=(2, 3), keepdim=True)
    images = mean + contrast * (images - mean)
    return images.clamp(0.0, 1.0)

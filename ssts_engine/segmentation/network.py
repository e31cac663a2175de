"""The paper's FCN: the head of ResNet18 and two resize-convolutions (section II.B).

conv1 7x7/2 (64) + BN + ReLU, no max-pool; a BasicBlock 64->64; a BasicBlock 64->128
stride 2; then twice nearest-neighbour upsampling x2 and a 3x3 convolution with ReLU; a
1x1 convolution to one channel of logits. The output has the input's size when the side
lengths are multiples of 4. The model takes RGB in 0..1 and applies ImageNet's
normalisation itself, so pretrained ResNet18 weights see what they were trained on.

With the default up-convolution widths (64, 32) the network has 405,953 parameters, the
~406k measured for the paper's FCN (the encoder alone has 313,664; widths (128, 64) would
give 535k, (64, 64) 424k).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Literal

import torch
import torch.nn.functional as nnf
from torch import Tensor, nn

from ..errors import PretrainedWeightsError, SstsError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
DEFAULT_UP_CHANNELS = (64, 32)


class BasicBlock(nn.Module):
    """ResNet's basic block: two 3x3 convolutions with batch norm and a skip connection.

    The attribute names are torchvision's, so its weights map one to one.
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)
        self.downsample: nn.Sequential | None = None
        if stride != 1 or in_channels != out_channels:
            self.downsample = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False), nn.BatchNorm2d(out_channels)
            )

    def forward(self, x: Tensor) -> Tensor:
        identity = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + identity)


class SstsFcn(nn.Module):
    """The paper's FCN. Input (N, 3, H, W) RGB in 0..1, H and W multiples of 4; output
    (N, 1, H, W) logits of "tool".

    Args:
        up_channels: output widths of the two resize-convolutions.
    """

    mean: Tensor
    std: Tensor

    def __init__(self, up_channels: tuple[int, int] = DEFAULT_UP_CHANNELS) -> None:
        super().__init__()
        if len(up_channels) != 2 or min(up_channels) < 1:
            raise SstsError(f"up_channels must be two positive widths, got {up_channels}")
        self.up_channels = (int(up_channels[0]), int(up_channels[1]))
        # Constants, not weights: kept out of the state dict and the checkpoint.
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.conv1 = nn.Conv2d(3, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.layer1 = BasicBlock(64, 64, stride=1)
        self.layer2 = BasicBlock(64, 128, stride=2)
        self.up1 = nn.Conv2d(128, self.up_channels[0], 3, padding=1)
        self.up2 = nn.Conv2d(self.up_channels[0], self.up_channels[1], 3, padding=1)
        self.score = nn.Conv2d(self.up_channels[1], 1, 1)
        self._init_weights()

    def _init_weights(self) -> None:
        # torchvision's ResNet initialisation for the encoder; He initialisation for the
        # decoder, which the paper initialises randomly.
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                mode: Literal["fan_in", "fan_out"] = "fan_out" if m.bias is None else "fan_in"
                nn.init.kaiming_normal_(m.weight, mode=mode, nonlinearity="relu")
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x: Tensor) -> Tensor:
        if x.ndim != 4 or x.shape[1] != 3 or x.shape[2] % 4 or x.shape[3] % 4:
            raise SstsError(
                f"the network takes (N, 3, H, W) with H and W multiples of 4, got {tuple(x.shape)}; "
                "resize or pad the frames"
            )
        x = (x - self.mean) / self.std
        x = self.relu(self.bn1(self.conv1(x)))
        x = self.layer2(self.layer1(x))
        x = nnf.relu(self.up1(nnf.interpolate(x, scale_factor=2.0, mode="nearest")))
        x = nnf.relu(self.up2(nnf.interpolate(x, scale_factor=2.0, mode="nearest")))
        return self.score(x)


def parameter_count(model: nn.Module) -> int:
    """The number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def resnet18_key_map(model: SstsFcn) -> dict[str, str]:
    """Our state-dict key -> torchvision resnet18's, for every tensor of the encoder."""
    mapping: dict[str, str] = {}
    for key in model.state_dict():
        head = key.split(".", 1)[0]
        if head in ("conv1", "bn1"):
            mapping[key] = key
        elif head in ("layer1", "layer2"):
            # Our layerK is torchvision's first block of layerK.
            mapping[key] = f"{head}.0.{key.split('.', 1)[1]}"
    return mapping


def load_resnet18_weights(model: SstsFcn, state_dict: Mapping[str, Tensor]) -> int:
    """Copy torchvision resnet18 weights onto the encoder (conv1, bn1, layer1.0, layer2.0).

    Other keys (layer1.1, layer3, fc, ...) are ignored. A missing `num_batches_tracked` is
    tolerated (older checkpoints lack it; it only counts batches).

    Returns:
        the number of tensors copied.

    Raises:
        PretrainedWeightsError: a needed key is missing, not a tensor, or has another shape.
    """
    ours = model.state_dict()
    pairs: list[tuple[Tensor, Tensor]] = []
    for key, source_key in resnet18_key_map(model).items():
        target = ours[key]
        if source_key not in state_dict:
            if key.endswith("num_batches_tracked"):
                continue
            raise PretrainedWeightsError(
                f"pretrained weights: key {source_key!r} is missing; expected a torchvision resnet18 "
                f"state dict (keys conv1.weight, bn1.*, layer1.0.*, layer2.0.*), got {len(state_dict)} keys "
                f"such as {sorted(state_dict)[:3]}"
            )
        value = state_dict[source_key]
        if not isinstance(value, Tensor):
            raise PretrainedWeightsError(
                f"pretrained weights: {source_key!r} is a {type(value).__name__}, expected a tensor"
            )
        if tuple(value.shape) != tuple(target.shape):
            raise PretrainedWeightsError(
                f"pretrained weights: {source_key!r} has shape {tuple(value.shape)}, expected "
                f"{tuple(target.shape)} (resnet18's); is this another architecture?"
            )
        pairs.append((target, value))
    # Checked first, copied after: a bad state dict leaves the model untouched.
    with torch.no_grad():
        for target, value in pairs:
            target.copy_(value)
    return len(pairs)

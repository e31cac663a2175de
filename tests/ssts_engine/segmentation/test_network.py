"""The FCN: architecture as the paper describes it, and torchvision resnet18 weights mapped onto it."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from ssts_engine import io
from ssts_engine.errors import PretrainedWeightsError, SstsError
from ssts_engine.segmentation import SstsFcn, load_resnet18_weights, parameter_count
from ssts_engine.segmentation.network import IMAGENET_MEAN, IMAGENET_STD


def torchvision_resnet18_state_dict(seed: int = 0) -> dict[str, torch.Tensor]:
    """Every key of torchvision's resnet18 state dict with its shape, filled with random values."""
    g = torch.Generator().manual_seed(seed)
    sd: dict[str, torch.Tensor] = {}

    def bn(prefix: str, c: int) -> None:
        sd[f"{prefix}.weight"] = torch.rand(c, generator=g) + 0.5
        sd[f"{prefix}.bias"] = torch.randn(c, generator=g)
        sd[f"{prefix}.running_mean"] = torch.randn(c, generator=g)
        sd[f"{prefix}.running_var"] = torch.rand(c, generator=g) + 0.5
        sd[f"{prefix}.num_batches_tracked"] = torch.tensor(1000 + c, dtype=torch.long)

    sd["conv1.weight"] = torch.randn(64, 3, 7, 7, generator=g)
    bn("bn1", 64)
    cin = 64
    for layer, c in ((1, 64), (2, 128), (3, 256), (4, 512)):
        for block in (0, 1):
            p = f"layer{layer}.{block}"
            first_in = cin if block == 0 else c
            sd[f"{p}.conv1.weight"] = torch.randn(c, first_in, 3, 3, generator=g)
            bn(f"{p}.bn1", c)
            sd[f"{p}.conv2.weight"] = torch.randn(c, c, 3, 3, generator=g)
            bn(f"{p}.bn2", c)
            if block == 0 and layer > 1:
                sd[f"{p}.downsample.0.weight"] = torch.randn(c, cin, 1, 1, generator=g)
                bn(f"{p}.downsample.1", c)
        cin = c
    sd["fc.weight"] = torch.randn(1000, 512, generator=g)
    sd["fc.bias"] = torch.randn(1000, generator=g)
    return sd


@pytest.mark.parametrize(("h", "w"), [(480, 480), (64, 64), (96, 128), (132, 100)])
def test_output_has_the_input_size_and_one_channel(h: int, w: int) -> None:
    model = SstsFcn().eval()
    with torch.inference_mode():
        out = model(torch.rand(2 if h < 480 else 1, 3, h, w))
    assert out.shape == (2 if h < 480 else 1, 1, h, w)
    assert torch.isfinite(out).all()


def test_sizes_that_are_not_multiples_of_4_are_refused() -> None:
    with pytest.raises(SstsError, match="multiples of 4"):
        SstsFcn()(torch.rand(1, 3, 66, 64))
    with pytest.raises(SstsError, match=r"\(N, 3, H, W\)"):
        SstsFcn()(torch.rand(1, 1, 64, 64))


def test_parameter_count_is_the_papers_406k() -> None:
    # Hand count: encoder 9408 + 128 + (2 * 36864 + 256) + (73728 + 147456 + 512 + 8192 + 256)
    # = 313,664; up1 128*9*64 + 64; up2 64*9*32 + 32; score 32 + 1.
    expected = 313_664 + (128 * 9 * 64 + 64) + (64 * 9 * 32 + 32) + 33
    assert parameter_count(SstsFcn()) == expected == 405_953
    assert abs(expected - 406_000) / 406_000 < 0.001


def test_architecture_follows_the_paper() -> None:
    model = SstsFcn()
    assert not any(isinstance(m, nn.MaxPool2d) for m in model.modules())
    c = model.conv1
    assert (c.in_channels, c.out_channels, c.kernel_size, c.stride, c.padding, c.bias) == (
        3,
        64,
        (7, 7),
        (2, 2),
        (3, 3),
        None,
    )
    assert model.layer1.conv1.stride == (1, 1) and model.layer1.downsample is None
    assert model.layer2.conv1.stride == (2, 2) and model.layer2.conv1.out_channels == 128
    assert model.layer2.downsample is not None and model.layer2.downsample[0].kernel_size == (1, 1)
    assert model.up1.kernel_size == (3, 3) and model.up2.kernel_size == (3, 3)
    assert model.score.kernel_size == (1, 1) and model.score.out_channels == 1


def test_imagenet_normalisation_happens_inside_the_model() -> None:
    model = SstsFcn().eval()
    seen: list[torch.Tensor] = []
    model.conv1.register_forward_hook(lambda _m, inputs, _out: seen.append(inputs[0]))
    x = torch.rand(1, 3, 32, 32)
    with torch.inference_mode():
        model(x)
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    torch.testing.assert_close(seen[0], (x - mean) / std)
    # Constants, not weights: the state dict (and so a checkpoint) does not carry them.
    assert "mean" not in model.state_dict() and "std" not in model.state_dict()


def test_resnet18_weights_land_in_the_right_modules() -> None:
    sd = torchvision_resnet18_state_dict()
    model = SstsFcn()
    up_before = model.up1.weight.detach().clone()
    copied = load_resnet18_weights(model, sd)
    # conv1 + bn1 (5 tensors), two blocks of 2 convs + 2 BNs, layer2's downsample conv + BN.
    assert copied == (1 + 5) + 2 * (1 + 5 + 1 + 5) + (1 + 5) == 36
    pairs = {
        "conv1.weight": model.conv1.weight,
        "bn1.running_var": model.bn1.running_var,
        "bn1.num_batches_tracked": model.bn1.num_batches_tracked,
        "layer1.0.conv1.weight": model.layer1.conv1.weight,
        "layer1.0.bn2.bias": model.layer1.bn2.bias,
        "layer2.0.conv1.weight": model.layer2.conv1.weight,
        "layer2.0.conv2.weight": model.layer2.conv2.weight,
        "layer2.0.bn1.running_mean": model.layer2.bn1.running_mean,
        "layer2.0.downsample.0.weight": model.layer2.downsample[0].weight,  # type: ignore[index]
        "layer2.0.downsample.1.weight": model.layer2.downsample[1].weight,  # type: ignore[index]
    }
    for key, ours in pairs.items():
        torch.testing.assert_close(ours.detach(), sd[key], msg=key)
    # The second blocks (layer1.1, layer2.1) are not ours; the decoder is untouched.
    assert not torch.equal(model.layer1.conv1.weight.detach(), sd["layer1.1.conv1.weight"])
    torch.testing.assert_close(model.up1.weight.detach(), up_before)


def test_a_missing_key_names_it_and_leaves_the_model_untouched() -> None:
    sd = torchvision_resnet18_state_dict()
    del sd["layer2.0.downsample.1.running_var"]
    model = SstsFcn()
    before = model.conv1.weight.detach().clone()
    with pytest.raises(PretrainedWeightsError, match=r"layer2\.0\.downsample\.1\.running_var.*missing"):
        load_resnet18_weights(model, sd)
    torch.testing.assert_close(model.conv1.weight.detach(), before)


def test_a_missing_batch_counter_is_tolerated() -> None:
    sd = {k: v for k, v in torchvision_resnet18_state_dict().items() if not k.endswith("num_batches_tracked")}
    assert load_resnet18_weights(SstsFcn(), sd) == 36 - 6  # one counter per batch norm


def test_a_wrong_shape_names_the_key_and_both_shapes() -> None:
    sd = torchvision_resnet18_state_dict()
    sd["layer1.0.conv2.weight"] = torch.zeros(64, 64, 5, 5)
    with pytest.raises(PretrainedWeightsError, match=r"layer1\.0\.conv2\.weight.*\(64, 64, 5, 5\).*\(64, 64, 3, 3\)"):
        load_resnet18_weights(SstsFcn(), sd)
    with pytest.raises(PretrainedWeightsError, match="missing"):
        load_resnet18_weights(SstsFcn(), {"fc.weight": torch.zeros(1000, 512)})


def test_io_reads_a_state_dict_file_and_refuses_other_files(tmp_path: Path) -> None:
    sd = torchvision_resnet18_state_dict()
    path = tmp_path / "resnet18.pth"
    torch.save(sd, path)
    loaded = io.read_state_dict(path)
    assert loaded.keys() == sd.keys()
    torch.testing.assert_close(loaded["layer2.0.conv1.weight"], sd["layer2.0.conv1.weight"])
    load_resnet18_weights(SstsFcn(), loaded)

    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"not a torch file at all")
    with pytest.raises(PretrainedWeightsError, match=r"garbage\.pth.*not a readable torch state dict"):
        io.read_state_dict(garbage)
    with pytest.raises(PretrainedWeightsError, match="no such file"):
        io.read_state_dict(tmp_path / "absent.pth")
    listed = tmp_path / "list.pth"
    torch.save([torch.zeros(1)], listed)
    with pytest.raises(PretrainedWeightsError, match="not a state dict"):
        io.read_state_dict(listed)

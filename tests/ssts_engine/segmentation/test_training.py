"""Training: the loss against a hand computation, augmentation alignment, input checks,
profiles, early stopping, determinism, and a real training on a synthetic surgery."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
import torch

from ssts_engine.errors import SstsError, TrainingDataError
from ssts_engine.segmentation import (
    AugmentConfig,
    Segmenter,
    TrainingConfig,
    TrainingProgress,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    grabcut_labels,
    profile,
    train,
)
from ssts_engine.segmentation._augment import AugmentParams, apply, sample_params
from ssts_engine.segmentation._device import resolve_device
from ssts_engine.segmentation._preprocess import images_to_tensor, masks_to_tensor
from ssts_engine.segmentation.training import weighted_bce
from ssts_engine.synth import generate, preset

TINY = TrainingConfig(input_size=32, epochs=2, batch_size=2, learning_rate=1e-3, device="cpu")


def frames(n: int, h: int = 40, w: int = 52, seed: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Frames with a bright bar (the tool) on noise, and its mask."""
    rng = np.random.default_rng(seed)
    images, masks = [], []
    for i in range(n):
        image = rng.integers(0, 120, (h, w, 3), dtype=np.uint8)
        mask = np.zeros((h, w), np.uint8)
        x = 4 + (3 * i) % (w - 12)
        mask[:, x : x + 8] = 1
        image[mask == 1] = (220, 210, 200)
        images.append(image)
        masks.append(mask)
    return images, masks


# ----------------------------------------------------------------------------- loss


def test_weighted_bce_matches_a_hand_computation() -> None:
    logits = torch.tensor([[0.0, 2.0], [-1.0, 3.0]]).view(1, 1, 2, 2)
    target = torch.tensor([[1.0, 0.0], [1.0, 0.25]]).view(1, 1, 2, 2)
    p = 1.0 / (1.0 + np.exp(-np.array([0.0, 2.0, -1.0, 3.0])))
    y = np.array([1.0, 0.0, 1.0, 0.25])
    expected = -np.mean(3.0 * y * np.log(p) + (1.0 - y) * np.log(1.0 - p))
    assert float(weighted_bce(logits, target, 3.0)) == pytest.approx(expected, rel=1e-6)
    # At p = 1/2 a tool pixel costs delta * ln 2, a background pixel ln 2.
    half = torch.zeros(1, 1, 1, 2)
    assert float(weighted_bce(half, torch.tensor([[[[1.0, 0.0]]]]), 3.0)) == pytest.approx(2 * math.log(2))


def test_adam_weight_decay_is_the_papers_l2_term() -> None:
    # One Adam step with weight_decay = lambda equals one on loss + lambda/2 ||w||^2.
    lam = 1e-4
    w0 = torch.tensor([0.5, -2.0, 3.0])
    a = w0.clone().requires_grad_(True)
    b = w0.clone().requires_grad_(True)
    opt_a = torch.optim.Adam([a], lr=0.01, weight_decay=lam)
    opt_b = torch.optim.Adam([b], lr=0.01)
    (a**2).sum().backward()
    ((b**2).sum() + lam / 2 * (b**2).sum()).backward()
    opt_a.step()
    opt_b.step()
    torch.testing.assert_close(a.detach(), b.detach())


# ----------------------------------------------------------------------------- augmentation


def _params(n: int = 1, size: int = 16, **kw: object) -> AugmentParams:
    base: dict[str, object] = {
        "hue": torch.zeros(n, dtype=torch.float64),
        "saturation": torch.ones(n, dtype=torch.float64),
        "contrast": torch.ones(n, dtype=torch.float64),
        "vertical_flip": torch.zeros(n, dtype=torch.bool),
        "horizontal_flip": torch.zeros(n, dtype=torch.bool),
        "crop": torch.tensor([[0, 0, size]] * n),
    }
    base.update(kw)
    return AugmentParams(**base)  # type: ignore[arg-type]


def _pattern(size: int = 16) -> tuple[torch.Tensor, torch.Tensor]:
    """An asymmetric L-shaped tool, the image grey 0.25 + 0.5 * mask (no clipping under ±20% contrast)."""
    mask = torch.zeros(1, 1, size, size)
    k = size / 16
    mask[..., round(2 * k) : round(12 * k), round(3 * k) : round(6 * k)] = 1
    mask[..., round(9 * k) : round(12 * k), round(3 * k) : round(14 * k)] = 1
    return 0.25 + 0.5 * mask.repeat(1, 3, 1, 1), mask


def test_flips_move_image_and_mask_together() -> None:
    image, mask = _pattern()
    out_image, out_mask = apply(image, mask, _params(horizontal_flip=torch.tensor([True])))
    np.testing.assert_array_equal(out_mask[0, 0].numpy(), np.fliplr(mask[0, 0].numpy()))
    np.testing.assert_allclose(out_image[0].numpy(), np.flip(image[0].numpy(), axis=2), atol=1e-6)
    out_image, out_mask = apply(image, mask, _params(vertical_flip=torch.tensor([True])))
    np.testing.assert_array_equal(out_mask[0, 0].numpy(), np.flipud(mask[0, 0].numpy()))
    np.testing.assert_allclose(out_image[0].numpy(), np.flip(image[0].numpy(), axis=1), atol=1e-6)


def test_a_crop_is_the_region_resized_back_like_opencv() -> None:
    image, mask = _pattern()
    out_image, out_mask = apply(image, mask, _params(crop=torch.tensor([[2, 3, 10]])))
    # OpenCV's bilinear resize uses the same half-pixel centres as align_corners=False.
    reference = cv2.resize(mask[0, 0, 2:12, 3:13].numpy(), (16, 16), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_allclose(out_mask[0, 0].numpy(), reference, atol=1e-5)
    np.testing.assert_allclose(out_image[0, 0].numpy(), 0.25 + 0.5 * reference, atol=1e-5)


def test_random_augmentation_keeps_image_and_mask_aligned() -> None:
    image, mask = _pattern(32)
    n = 24
    g = torch.Generator().manual_seed(3)
    params = sample_params(n, 32, AugmentConfig(crop_min=0.6), g)
    out_image, out_mask = apply(image.repeat(n, 1, 1, 1), mask.repeat(n, 1, 1, 1), params)
    assert out_image.shape == (n, 3, 32, 32) and out_mask.shape == (n, 1, 32, 32)
    assert bool(params.horizontal_flip.any() & ~params.horizontal_flip.all())
    assert bool((params.crop[:, 2] < 32).all())
    for i in range(n):
        # Colour changes of a grey image are affine in it, so image = a + b * mask exactly.
        m = out_mask[i, 0].flatten().double().numpy()
        v = out_image[i].double().numpy().reshape(3, -1)
        np.testing.assert_allclose(v[0], v[1], atol=1e-5)
        b, a = np.polyfit(m, v[0], 1)
        np.testing.assert_allclose(v[0], a + b * m, atol=1e-5)
        assert 0.8 * 0.5 - 1e-6 <= b <= 1.2 * 0.5 + 1e-6


def test_colour_changes_stay_within_the_papers_ranges() -> None:
    g = torch.Generator().manual_seed(0)
    p = sample_params(2000, 64, AugmentConfig(), g)
    assert float(p.hue.abs().max()) <= 0.01
    assert 0.8 <= float(p.saturation.min()) <= float(p.saturation.max()) <= 1.2
    assert 0.8 <= float(p.contrast.min()) <= float(p.contrast.max()) <= 1.2
    assert 0.45 < float(p.vertical_flip.double().mean()) < 0.55
    side = p.crop[:, 2]
    assert int(side.min()) >= round(0.8 * 64) and int(side.max()) <= 64
    assert bool(((p.crop[:, 0] + side) <= 64).all() and ((p.crop[:, 1] + side) <= 64).all())
    # Saturation 0 would be grey; a saturation factor turns a coloured pixel's chroma by that factor.
    red = torch.tensor([0.8, 0.2, 0.2]).view(1, 3, 1, 1).expand(1, 3, 4, 4).contiguous()
    out, _ = apply(red, torch.zeros(1, 1, 4, 4), _params(1, 4, saturation=torch.tensor([1.2], dtype=torch.float64)))
    grey = 0.299 * 0.8 + 0.587 * 0.2 + 0.114 * 0.2
    np.testing.assert_allclose(out[0, :, 0, 0].numpy(), grey + 1.2 * (np.array([0.8, 0.2, 0.2]) - grey), atol=1e-5)


# ----------------------------------------------------------------------------- config and inputs


def test_profiles() -> None:
    paper = profile("paper")
    assert (paper.input_size, paper.learning_rate, paper.epochs, paper.batch_size) == (480, 0.01, 1000, None)
    assert (paper.pos_weight, paper.weight_decay, paper.holdout_frames) == (3.0, 1e-4, 0)
    assert paper == TrainingConfig()
    fast = profile("fast")
    assert fast.input_size < 480 and fast.epochs < 1000 and fast.holdout_frames == 3 and fast.patience
    assert paper.holdout_projected and not fast.holdout_projected  # fast validates on corrected frames only
    assert fast.grabcut_labels and not paper.grabcut_labels
    assert paper.threshold == 0.5 and fast.threshold == fast.pos_weight / (fast.pos_weight + 1) == 0.75
    with pytest.raises(SstsError, match=r"unknown training profile 'slow'.*paper.*fast"):
        profile("slow")


def test_config_round_trips_and_refuses_bad_values() -> None:
    config = profile("fast")
    assert TrainingConfig.from_dict(config.to_dict()) == config
    with pytest.raises(SstsError, match="multiple of 4"):
        TrainingConfig(input_size=250)
    with pytest.raises(SstsError, match="epochs"):
        TrainingConfig(epochs=0)
    with pytest.raises(SstsError, match="crop_min"):
        AugmentConfig(crop_min=0)


def test_device_choice() -> None:
    if not torch.cuda.is_available() and not torch.backends.mps.is_available():
        assert resolve_device("auto").type == "cpu"
    if not torch.cuda.is_available():
        with pytest.raises(SstsError, match="CUDA is not available"):
            resolve_device("cuda")
    with pytest.raises(SstsError, match="unknown device 'tpu'"):
        resolve_device("tpu")


def test_bad_training_inputs_are_refused() -> None:
    images, masks = frames(3)
    with pytest.raises(TrainingDataError, match="3 images but 2 masks"):
        train(images, masks[:2], TINY)
    with pytest.raises(TrainingDataError, match="at least 2"):
        train(images[:1], masks[:1], TINY)
    with pytest.raises(TrainingDataError, match=r"masks\[1\] has shape \(40, 50\)"):
        train(images, [masks[0], masks[1][:, :50], masks[2]], TINY)
    with pytest.raises(TrainingDataError, match=r"masks\[2\].*0 and 1.*mask > 0"):
        train(images, [masks[0], masks[1], masks[2] * 255], TINY)
    with pytest.raises(TrainingDataError, match=r"images\[0\].*RGB uint8"):
        train([images[0].astype(np.float32), *images[1:]], masks, TINY)


def test_frames_of_any_size_are_resized_to_the_input() -> None:
    images, masks = frames(2, h=57, w=75)
    x, y = images_to_tensor(images, 32), masks_to_tensor(masks, 32)
    assert x.shape == (2, 3, 32, 32) and y.shape == (2, 1, 32, 32)
    assert 0 <= float(x.min()) <= float(x.max()) <= 1
    assert 0 <= float(y.min()) <= float(y.max()) <= 1


# ----------------------------------------------------------------------------- training


def test_progress_history_and_notice() -> None:
    images, masks = frames(8)
    seen: list[TrainingProgress] = []
    config = TrainingConfig(input_size=32, epochs=3, batch_size=4, holdout_frames=3, device="cpu")
    trained = train(images, masks, config, progress=seen.append)
    assert [p.epoch for p in seen] == [1, 2, 3] and {p.total_epochs for p in seen} == {3}
    # At most a quarter of the frames are held out.
    assert len(trained.heldout_frames) == 2 and len(trained.train_frames) == 6
    assert sorted(trained.heldout_frames + trained.train_frames) == list(range(8))
    h = trained.history
    assert len(h.train_loss) == len(h.heldout_loss) == len(h.heldout_iou) == 3
    assert all(p.heldout_loss is not None and 0 <= (p.heldout_iou or 0) <= 1 for p in seen)
    assert h.heldout_loss[h.best_epoch - 1] == min(h.heldout_loss)
    assert not trained.pretrained and "random weights" in trained.notices[0]
    assert not trained.model.training and next(trained.model.parameters()).device.type == "cpu"


def test_training_stops_after_patience_epochs_and_keeps_the_best_weights() -> None:
    # Masks of pure noise: nothing generalises, so the held-out loss stops improving at once.
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (32, 32, 3), dtype=np.uint8) for _ in range(8)]
    masks = [(rng.random((32, 32)) < 0.3).astype(np.uint8) for _ in range(8)]
    config = TrainingConfig(input_size=32, epochs=12, batch_size=2, holdout_frames=2, patience=2, device="cpu")
    trained = train(images, masks, config)
    h = trained.history
    assert h.stopped_early
    assert len(h.train_loss) == h.best_epoch + 2 < config.epochs
    assert h.heldout_loss[h.best_epoch - 1] == min(h.heldout_loss)
    # The returned weights are those of the best epoch: they give its held-out loss again.
    held = list(trained.heldout_frames)
    x = images_to_tensor([images[i] for i in held], 32)
    y = masks_to_tensor([masks[i] for i in held], 32)
    with torch.inference_mode():
        loss = float(weighted_bce(trained.model(x), y, 3.0))
    assert loss == pytest.approx(h.heldout_loss[h.best_epoch - 1], rel=1e-5)
    assert loss != pytest.approx(h.heldout_loss[-1], rel=1e-5)


def test_same_seed_same_weights_other_seed_other_weights() -> None:
    images, masks = frames(4)
    state_before = torch.random.get_rng_state()
    a = train(images, masks, TINY).model.state_dict()
    b = train(images, masks, TINY).model.state_dict()
    c = train(images, masks, dataclasses.replace(TINY, seed=1)).model.state_dict()
    assert a.keys() == b.keys()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)
    # Training seeds its own generators: the caller's global RNG is left as it was.
    assert torch.equal(torch.random.get_rng_state(), state_before)


@pytest.mark.slow
def test_grabcut_labels_option_trains_on_grabcuts_segmentations() -> None:
    images, truths = frames(4)
    # Labels three pixels too wide on each side, as a projection beside the tool's edge is.
    wide = [cv2.dilate(t, np.ones((1, 7), np.uint8)) for t in truths]
    refined = dataclasses.replace(TINY, grabcut_labels=True)
    weights = train(images, wide, refined).model.state_dict()
    same = train(images, grabcut_labels(images, wide), TINY).model.state_dict()
    plain = train(images, wide, TINY).model.state_dict()
    assert all(torch.equal(weights[k], same[k]) for k in weights)
    assert not all(torch.equal(weights[k], plain[k]) for k in weights)


@pytest.mark.slow
def test_training_on_a_synthetic_surgery_segments_unseen_frames() -> None:
    # Measured: mean IoU 0.846 (min 0.844) on the 8 unseen frames; 96 px gives 0.886 at twice the time.
    surgery = generate(preset("phantom", seed=0, frame_count=16))
    drawn = [surgery.frame(i) for i in range(16)]
    seen, unseen = drawn[0::2], drawn[1::2]
    config = TrainingConfig(input_size=80, epochs=12, learning_rate=1e-3, schedule="cosine", batch_size=4, device="cpu")
    trained = train([im for im, _ in seen], [gt for _, gt in seen], config)
    segmenter = Segmenter(checkpoint_from_bytes(checkpoint_to_bytes(trained)), device="cpu")
    ious = []
    for result, (_, gt) in zip(segmenter.segment(enumerate(im for im, _ in unseen)), unseen, strict=True):
        assert result.mask.shape == gt.shape == (570, 760)
        union = np.count_nonzero(result.mask | gt)
        ious.append(np.count_nonzero(result.mask & gt) / union)
    assert min(ious) > 0.7, ious


# ----------------------------------------------------------------------------- field of view


def test_pixels_outside_the_view_take_no_part_in_the_loss() -> None:
    images, masks = frames(6)
    view = np.zeros(masks[0].shape, bool)
    view[4:36, 6:46] = True  # a frame's border shows nothing
    # Labels that differ only beyond the view (a mask drawn over black pixels, or none) ...
    drawn_over = [np.where(view, m, 1).astype(np.uint8) for m in masks]
    config = dataclasses.replace(TINY, epochs=3, holdout_frames=2)

    def weights(labels: list[np.ndarray], with_view: bool) -> list[torch.Tensor]:
        trained = train(images, labels, config, view=view if with_view else None)
        return [p.detach().clone() for p in trained.model.parameters()]

    kept = weights(masks, True)
    # ... train the same network when the view is given, and another one when it is not.
    assert all(torch.equal(a, b) for a, b in zip(kept, weights(drawn_over, True), strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(weights(masks, False), weights(drawn_over, False), strict=True))


def test_a_view_off_the_frames_grid_is_refused() -> None:
    images, masks = frames(3)
    with pytest.raises(TrainingDataError, match="field of view"):
        train(images, masks, TINY, view=np.ones((10, 10), bool))


def test_weighted_bce_in_view_is_the_mean_over_the_seen_pixels() -> None:
    logits = torch.tensor([[0.0, 2.0], [-1.0, 3.0]]).view(1, 1, 2, 2)
    target = torch.tensor([[1.0, 0.0], [1.0, 1.0]]).view(1, 1, 2, 2)
    seen = torch.tensor([[1.0, 1.0], [0.0, 0.0]]).view(1, 1, 2, 2)
    top = weighted_bce(logits[..., :1, :], target[..., :1, :], 2.0)
    assert float(weighted_bce(logits, target, 2.0, seen)) == pytest.approx(float(top), rel=1e-6)

"""Inference: streams frames lazily, returns maps on each frame's grid, and agrees with the network."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest
import torch

from ssts_engine.errors import SstsError
from ssts_engine.segmentation import (
    Checkpoint,
    Segmenter,
    TrainingConfig,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    frame_confidence,
    train,
)
from ssts_engine.segmentation._device import inference_precision


@pytest.fixture(scope="module")
def checkpoint() -> Checkpoint:
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (30, 44, 3), dtype=np.uint8) for _ in range(3)]
    masks = [(rng.random((30, 44)) < 0.2).astype(np.uint8) for _ in range(3)]
    trained = train(images, masks, TrainingConfig(input_size=32, epochs=1, batch_size=2, device="cpu"))
    return checkpoint_from_bytes(checkpoint_to_bytes(trained))


def test_segment_streams_its_input_a_batch_at_a_time(checkpoint: Checkpoint) -> None:
    pulled: list[int] = []

    def video() -> Iterator[tuple[int, np.ndarray]]:
        rng = np.random.default_rng(1)
        for i in range(10):
            pulled.append(i)
            yield 100 + i, rng.integers(0, 255, (24, 36, 3), dtype=np.uint8)

    results = Segmenter(checkpoint, device="cpu", batch_size=3).segment(video())
    assert pulled == []  # a generator: nothing is read before the first result is asked for
    first = next(results)
    assert first.index == 100 and len(pulled) == 3
    rest = list(results)
    assert [r.index for r in rest] == list(range(101, 110)) and len(pulled) == 10


def test_outputs_are_on_each_frames_grid(checkpoint: Checkpoint) -> None:
    rng = np.random.default_rng(2)
    sizes = [(37, 53), (61, 45), (9, 11), (32, 32)]
    frames = [(i, rng.integers(0, 255, (h, w, 3), dtype=np.uint8)) for i, (h, w) in enumerate(sizes)]
    segmenter = Segmenter(checkpoint, device="cpu", batch_size=2)
    out = list(segmenter.segment(frames))
    assert [r.index for r in out] == [0, 1, 2, 3]
    for r, (h, w) in zip(out, sizes, strict=True):
        assert r.probability.shape == (h, w) and r.probability.dtype == np.float32
        assert r.mask.shape == (h, w) and r.mask.dtype == np.uint8
        assert 0 <= r.probability.min() <= r.probability.max() <= 1
        np.testing.assert_array_equal(r.mask, (r.probability >= checkpoint.threshold).astype(np.uint8))
    assert segmenter.stats.frames == 4 and segmenter.stats.frames_per_second > 0


def test_at_the_input_size_it_is_the_networks_sigmoid(checkpoint: Checkpoint) -> None:
    image = np.random.default_rng(3).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    (result,) = Segmenter(checkpoint, device="cpu").segment([(7, image)])
    x = torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255.0
    with torch.inference_mode():
        expected = torch.sigmoid(checkpoint.model(x))[0, 0].numpy()
    np.testing.assert_allclose(result.probability, expected, atol=1e-6)
    low = Segmenter(checkpoint, device="cpu", threshold=0.01)
    assert low.segment([(7, image)]).__next__().mask.sum() >= result.mask.sum()


def test_mixed_precision_stays_close_to_float32(checkpoint: Checkpoint) -> None:
    rng = np.random.default_rng(4)
    frames = [(i, rng.integers(0, 255, (45, 61, 3), dtype=np.uint8)) for i in range(4)]
    exact = Segmenter(checkpoint, device="cpu")
    mixed = Segmenter(checkpoint, device="cpu", mixed_precision=True)
    assert exact.precision is None and mixed.precision == inference_precision(torch.device("cpu"), True)
    for a, b in zip(exact.segment(frames), mixed.segment(frames), strict=True):
        np.testing.assert_allclose(b.probability, a.probability, atol=0.02)
        np.testing.assert_array_equal(b.mask, (b.probability >= checkpoint.threshold).astype(np.uint8))


def test_inference_precision_per_device_and_choice() -> None:
    assert inference_precision(torch.device("cuda")) == torch.float16
    assert inference_precision(torch.device("cuda"), False) is None
    assert inference_precision(torch.device("cpu")) is None  # float32 unless asked
    assert inference_precision(torch.device("cpu"), False) is None
    assert inference_precision(torch.device("mps"), True) is None


def test_bad_frames_and_settings_are_refused(checkpoint: Checkpoint) -> None:
    segmenter = Segmenter(checkpoint, device="cpu")
    with pytest.raises(SstsError, match=r"frame 5: expected an RGB uint8 image"):
        list(segmenter.segment([(5, np.zeros((8, 8), np.uint8))]))
    with pytest.raises(SstsError, match="batch_size"):
        Segmenter(checkpoint, batch_size=0)
    with pytest.raises(SstsError, match="threshold"):
        Segmenter(checkpoint, threshold=1.5)


def test_frame_confidence_is_high_for_a_clear_frame_with_or_without_a_tool() -> None:


    empty = np.full((40, 50), 0.01, np.float32)
    assert frame_confidence(empty, empty >= 0.5) == 1.0  # no tool, and sure of it: not the least certain
    crisp = empty.copy()
    crisp[10:20, 10:30] = 0.99
    assert frame_confidence(crisp, crisp >= 0.5) == pytest.approx(0.98)
    doubtful = empty.copy()
    doubtful[10:20, 10:30] = 0.55  # a blob the network half believes, below the threshold
    assert frame_confidence(doubtful, doubtful >= 0.75) == pytest.approx(0.10)
    # Independent of how much plain background the frame has around the contested region.
    wide = np.full((400, 500), 0.01, np.float32)
    wide[10:20, 10:30] = 0.55
    assert frame_confidence(wide, wide >= 0.75) == pytest.approx(0.10)


def test_frame_confidence_checks_shapes() -> None:


    with pytest.raises(SstsError, match="one shape"):
        frame_confidence(np.zeros((4, 5), np.float32), np.zeros((5, 4), bool))


def test_nothing_outside_the_calibrations_field_of_view_is_tool(checkpoint: Checkpoint) -> None:
    from ssts_engine.field_of_view import FieldOfView

    circle = FieldOfView("circle", centre_px=(22.0, 15.0), radius_px=12.0, source="detected")
    seen = dataclasses.replace(checkpoint, calibration={"field_of_view": circle.to_dict()})
    frame = np.full((30, 44, 3), 230, np.uint8)
    everywhere = next(Segmenter(checkpoint, device="cpu", threshold=1e-6).segment([(0, frame)]))
    assert everywhere.mask.all()  # at this threshold every pixel is tool ...
    kept = next(Segmenter(seen, device="cpu", threshold=1e-6).segment([(0, frame)]))
    inside = circle.mask(44, 30)
    assert kept.mask[inside].all() and not kept.mask[~inside].any()  # ... but only in view
    assert not kept.probability[~inside].any()

"""The engine's segmentation workflows: a training config from a profile, a video segmented
with the CRF, as both the CLI and the service run them."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest

from ssts_engine.errors import SstsError
from ssts_engine.segmentation import (
    VIDEO_CRF,
    Segmenter,
    TrainingConfig,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    dense_crf,
    profile,
    segment_video,
    train,
    training_config,
)


def test_a_training_config_is_its_profile_with_the_overrides() -> None:
    assert training_config("paper") == dataclasses.replace(profile("paper"), seed=0, device="auto")
    fast = training_config("fast", epochs=3, seed=7, device="cpu", grabcut_labels=False)
    assert (fast.epochs, fast.seed, fast.device, fast.grabcut_labels) == (3, 7, "cpu", False)
    assert fast.learning_rate == profile("fast").learning_rate
    with pytest.raises(SstsError, match="one of"):
        training_config("slow")
    with pytest.raises(SstsError, match="at least 1"):
        training_config("fast", epochs=0)


def test_segment_video_applies_the_crf_and_holds_only_a_batch() -> None:
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (30, 44, 3), dtype=np.uint8) for _ in range(3)]
    masks = [(rng.random((30, 44)) < 0.2).astype(np.uint8) for _ in range(3)]
    trained = train(images, masks, TrainingConfig(input_size=32, epochs=1, batch_size=2, device="cpu"))
    segmenter = Segmenter(checkpoint_from_bytes(checkpoint_to_bytes(trained)), device="cpu", batch_size=2)
    frames = {i: rng.integers(0, 255, (30, 44, 3), dtype=np.uint8) for i in range(5)}
    pulled: list[int] = []

    def video() -> Iterator[tuple[int, np.ndarray]]:
        for i, image in frames.items():
            pulled.append(i)
            yield i, image

    results = segment_video(segmenter, video(), crf=True)
    first = next(results)
    assert len(pulled) == 2  # one batch read, not the video
    for result in [first, *results]:
        assert np.array_equal(result.mask, dense_crf(frames[result.index], result.probability, VIDEO_CRF))
    plain = list(segment_video(segmenter, frames.items()))
    assert [r.index for r in plain] == list(frames)
    assert all(np.array_equal(r.mask, (r.probability >= segmenter.threshold).astype(np.uint8)) for r in plain)

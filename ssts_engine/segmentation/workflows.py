"""The engine's segmentation workflows, as the CLI and the service run them: a training
config from a named profile, and a video's frames segmented with the optional CRF."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import SstsError
from .crf import CrfConfig, dense_crf
from .inference import SegmentedFrame, Segmenter
from .training import PROFILES, TrainingConfig, profile

# The CRF runs at half resolution: it keeps its effect at a quarter of the cost (docs/benchmarks.md).
VIDEO_CRF = CrfConfig(scale=0.5)


def training_config(
    profile_name: str,
    *,
    epochs: int | None = None,
    seed: int = 0,
    device: str = "auto",
    grabcut_labels: bool | None = None,
) -> TrainingConfig:
    """The named profile (`PROFILES`) with the caller's overrides (None keeps the profile's).

    Raises:
        SstsError: an unknown profile or fewer than one epoch.
    """
    if profile_name not in PROFILES:
        raise SstsError(f"the profile must be one of {', '.join(PROFILES)}, got '{profile_name}'")
    if epochs is not None and epochs < 1:
        raise SstsError(f"epochs must be at least 1, got {epochs}")
    changes: dict[str, Any] = {"seed": seed, "device": device}
    if epochs is not None:
        changes["epochs"] = epochs
    if grabcut_labels is not None:
        changes["grabcut_labels"] = grabcut_labels
    return dataclasses.replace(profile(profile_name), **changes)


def segment_video(
    segmenter: Segmenter,
    frames: Iterable[tuple[int, NDArray[np.uint8]]],
    crf: bool = False,
    crf_config: CrfConfig = VIDEO_CRF,
) -> Iterator[SegmentedFrame]:
    """Segment (index, RGB frame) pairs lazily, in order; with `crf`, each frame's mask is the
    dense CRF's on the network's probability (the probability stays the network's). Only the
    segmenter's current batch of frames is held at any time."""
    held: dict[int, NDArray[np.uint8]] = {}

    def remembered() -> Iterator[tuple[int, NDArray[np.uint8]]]:
        for index, image in frames:
            held[index] = image  # the CRF needs the frame again, once its batch is through
            yield index, image

    for result in segmenter.segment(remembered() if crf else frames):
        if crf:
            result = SegmentedFrame(result.index, result.probability,
                                    dense_crf(held.pop(result.index), result.probability, crf_config))
        yield result

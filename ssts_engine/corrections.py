"""Labellers' corrections: frames whose masks a person drew or fixed in a labelling tool.

A correction is the strongest evidence the engine gets: calibration uses it to anchor the
hand-eye search, training takes it over the projection's label of the same frame.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import SstsError
from .kinematics import ArmJoints

LabelMap = NDArray[np.uint8]


@dataclass(frozen=True)
class CorrectedFrame:
    """A corrected frame: its 0-based index, the raw RGB image as uploaded (H, W, 3), the
    joint values of each arm at its timestamp, and its label map on the same raw grid, (H, W)
    uint8: 0 background, i + 1 where `surgery.arms[i]` is. An arm with no pixel is one the
    labeller saw nowhere in the frame."""

    index: int
    image: NDArray[np.uint8]
    joints: tuple[ArmJoints, ...]
    labels: LabelMap

    def __post_init__(self) -> None:
        if self.labels.shape != self.image.shape[:2] or self.labels.dtype != np.uint8:
            raise SstsError(
                f"frame {self.index}: the corrected label map must be uint8 of the frame's size "
                f"{self.image.shape[1]}x{self.image.shape[0]}, got {self.labels.dtype} "
                f"{self.labels.shape[1] if self.labels.ndim > 1 else '?'}x{self.labels.shape[0]}"
            )
        arms = len(self.joints)
        if int(self.labels.max(initial=0)) > arms:
            raise SstsError(
                f"frame {self.index}: the corrected label map has value {int(self.labels.max())}, "
                f"but the surgery has {arms} arm(s) (values 0 to {arms})"
            )

    def arm_mask(self, arm: int) -> NDArray[np.bool_]:
        """Where arm `arm` (0-based) is, by the labeller."""
        return np.asarray(self.labels == arm + 1)

    @property
    def tool(self) -> NDArray[np.bool_]:
        """Where any arm is, by the labeller."""
        return np.asarray(self.labels > 0)


@dataclass(frozen=True)
class TrainingLabels:
    """The frames a network trains on, in frame order: their 0-based indices, their 0/1 tool
    masks, and which of them a labeller corrected (the rest are the projection's labels)."""

    frames: tuple[int, ...]
    masks: tuple[NDArray[np.uint8], ...]
    corrected: tuple[bool, ...]

    @property
    def corrected_count(self) -> int:
        return sum(self.corrected)


def merge_training_labels(
    projected: Mapping[int, NDArray[np.uint8]], corrected: Mapping[int, LabelMap]
) -> TrainingLabels:
    """The calibration's projected labels with the corrections laid over them: on a frame that
    has both, the correction wins; a corrected frame the calibration did not use is added.

    Args:
        projected: frame index -> 0/1 tool mask (the calibration's labels at T*).
        corrected: frame index -> label map (0 background, i + 1 arm i) a labeller gave.
    """
    frames = tuple(sorted(set(projected) | set(corrected)))
    masks: list[NDArray[np.uint8]] = []
    flags: list[bool] = []
    for index in frames:
        if index in corrected:
            masks.append((np.asarray(corrected[index]) > 0).astype(np.uint8))
            flags.append(True)
        else:
            masks.append((np.asarray(projected[index]) > 0).astype(np.uint8))
            flags.append(False)
    return TrainingLabels(frames, tuple(masks), tuple(flags))


def corrected_indices(corrections: Sequence[CorrectedFrame]) -> tuple[int, ...]:
    return tuple(sorted(c.index for c in corrections))

from dataclasses import dataclass

import numpy as np
import pytest

from ssts_engine.calibration import CalibrationFrame
from ssts_engine.frames import default_calibration_frames
from ssts_engine.synth import SyntheticSurgery, generate, preset


@dataclass(frozen=True)
class Case:
    synth: SyntheticSurgery
    frames: list[CalibrationFrame]
    truth: dict[int, np.ndarray]


def make_case(name: str, seed: int = 0) -> Case:
    synth = generate(preset(name, seed=seed, frame_count=300))  # type: ignore[arg-type]
    frames, truth = [], {}
    for i in default_calibration_frames(300):
        image, gt = synth.frame(i)
        frames.append(CalibrationFrame(index=i, image=image, joints=synth.commanded_joints[i]))
        truth[i] = gt
    return Case(synth, frames, truth)


def mean_iou(labels: dict[int, np.ndarray], truth: dict[int, np.ndarray]) -> float:
    values = []
    for i, gt in truth.items():
        union = np.count_nonzero(labels[i].astype(bool) | gt.astype(bool))
        values.append(np.count_nonzero(labels[i].astype(bool) & gt.astype(bool)) / union if union else 1.0)
    return float(np.mean(values))


@pytest.fixture(scope="session")
def invivo_case() -> Case:
    return make_case("invivo")


@pytest.fixture(scope="session")
def colon_case() -> Case:
    return make_case("colon")

"""The job kinds, one module each: its params, its checks before it is queued, its phases.

The endpoint's schema, the service, the runner and the worker look a kind up in `KINDS`
instead of branching on types.
"""

from __future__ import annotations

from typing import Any, Literal

from . import calibrate, pipeline, retrain, segment, train
from .base import JobKind, Phase
from .calibrate import CalibrateParams
from .pipeline import PipelineParams
from .retrain import RetrainParams
from .segment import SegmentParams
from .train import TrainParams

KindName = Literal["calibrate", "train", "segment", "pipeline", "retrain"]
AnyParams = CalibrateParams | TrainParams | SegmentParams | PipelineParams | RetrainParams
KINDS: dict[str, JobKind[Any]] = {
    k.name: k for k in (calibrate.KIND, train.KIND, segment.KIND, pipeline.KIND, retrain.KIND)
}

__all__ = [
    "KINDS",
    "AnyParams",
    "CalibrateParams",
    "JobKind",
    "KindName",
    "Phase",
    "PipelineParams",
    "RetrainParams",
    "SegmentParams",
    "TrainParams",
]

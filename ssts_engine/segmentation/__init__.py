"""Tool segmentation: the paper's FCN, its training on calibration labels and labellers' corrections,
checkpoints and streaming inference, CRF post-processing, metrics, the GrabCut baseline, and which
frames to correct next."""

from ..suggestions import FrameDoubt, Suggestion, frame_doubt, suggest_frames, usefulness
from ._augment import AugmentConfig
from .baselines import grabcut_baseline, grabcut_labels
from .checkpoint import Checkpoint, checkpoint_from_bytes, checkpoint_to_bytes
from .crf import CrfConfig, dense_crf, refine_probability
from .inference import InferenceStats, SegmentedFrame, Segmenter, frame_confidence
from .metrics import ConfusionCounts, MetricsAccumulator, RocCurve, SegmentationMetrics, confusion_counts, evaluate
from .network import SstsFcn, load_resnet18_weights, parameter_count
from .training import (
    PROFILES,
    TrainedModel,
    TrainingConfig,
    TrainingHistory,
    TrainingProgress,
    profile,
    train,
)
from .workflows import VIDEO_CRF, segment_video, training_config

__all__ = [
    "PROFILES",
    "VIDEO_CRF",
    "AugmentConfig",
    "Checkpoint",
    "ConfusionCounts",
    "CrfConfig",
    "FrameDoubt",
    "InferenceStats",
    "MetricsAccumulator",
    "RocCurve",
    "SegmentationMetrics",
    "SegmentedFrame",
    "Segmenter",
    "SstsFcn",
    "Suggestion",
    "TrainedModel",
    "TrainingConfig",
    "TrainingHistory",
    "TrainingProgress",
    "checkpoint_from_bytes",
    "checkpoint_to_bytes",
    "confusion_counts",
    "dense_crf",
    "evaluate",
    "frame_confidence",
    "frame_doubt",
    "grabcut_baseline",
    "grabcut_labels",
    "load_resnet18_weights",
    "parameter_count",
    "profile",
    "refine_probability",
    "segment_video",
    "suggest_frames",
    "train",
    "training_config",
    "usefulness",
]

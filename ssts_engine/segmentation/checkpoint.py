"""Trained networks as safetensors bytes: weights plus what is needed to use them.

safetensors holds only tensors and string metadata, so loading a checkpoint runs no code
(unlike a pickle). The metadata is one JSON document under the key "ssts": the format and
its version, the network's widths, the input size, the threshold, the training config and
history, the calibration the labels came from (an opaque dict from the caller), and the
versions of ssts and torch that wrote it.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from typing import Any

import numpy as np
import safetensors.torch
import torch

from ..errors import CheckpointError, SstsError
from .network import SstsFcn
from .training import TrainedModel, TrainingConfig

FORMAT = "ssts-segmentation"
FORMAT_VERSION = 1
METADATA_KEY = "ssts"


@dataclass(frozen=True, eq=False)
class Checkpoint:
    """A network ready to use (CPU, eval mode) and its metadata.

    Attributes:
        model: the network with its trained weights.
        input_size: side of the square input it was trained at.
        threshold: probability from which a pixel is tool.
        training_config: how it was trained.
        calibration: the caller's description of the calibration behind the labels.
        versions: "ssts" and "torch" versions that wrote it.
        metadata: the whole metadata document.
    """

    model: SstsFcn
    input_size: int
    threshold: float
    training_config: TrainingConfig
    calibration: dict[str, Any] = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict, repr=False)


def checkpoint_to_bytes(
    trained: TrainedModel, calibration: Mapping[str, Any] | None = None, threshold: float | None = None
) -> bytes:
    """Serialise a trained network as safetensors bytes.

    Args:
        trained: what `train` returned.
        calibration: JSON-ready facts about the calibration, e.g. {"T_cam_robot": ..., "score": ...};
            numpy arrays and scalars are converted.
        threshold: probability from which a pixel is tool, in (0, 1); None takes the training
            config's (0.5 by default).

    Raises:
        CheckpointError: a bad threshold, or a calibration JSON cannot hold.
    """
    threshold = trained.config.threshold if threshold is None else threshold
    if not 0 < threshold < 1:
        raise CheckpointError(f"threshold must be in (0, 1), got {threshold}")
    doc = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "network": {"up_channels": list(trained.model.up_channels)},
        "input_size": trained.config.input_size,
        "threshold": float(threshold),
        "training_config": trained.config.to_dict(),
        "history": trained.history.to_dict(),
        "pretrained": trained.pretrained,
        "train_frames": list(trained.train_frames),
        "heldout_frames": list(trained.heldout_frames),
        "calibration": dict(calibration or {}),
        "versions": {"ssts": _version("ssts"), "torch": torch.__version__},
    }
    try:
        text = json.dumps(doc, allow_nan=False, default=_json_default)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(
            f"the checkpoint metadata cannot be written as JSON ({exc}); give the calibration as "
            "numbers, strings, lists and dicts without NaN"
        ) from exc
    tensors = {k: v.detach().cpu().contiguous() for k, v in trained.model.state_dict().items()}
    return safetensors.torch.save(tensors, metadata={METADATA_KEY: text})


def checkpoint_from_bytes(data: bytes) -> Checkpoint:
    """Read a checkpoint written by `checkpoint_to_bytes`.

    Raises:
        CheckpointError: not a safetensors file, not an SSTS segmentation checkpoint, a newer
            format, or weights that do not fit the network.
    """
    doc = _metadata(data)
    try:
        tensors = safetensors.torch.load(bytes(data))
    except Exception as exc:  # safetensors raises its own error types, and others on truncation
        raise CheckpointError(
            f"the checkpoint's tensors cannot be read ({exc}): the file is truncated or corrupt"
        ) from exc
    try:
        up = doc["network"]["up_channels"]
        model = SstsFcn((int(up[0]), int(up[1])))
        input_size = int(doc["input_size"])
        threshold = float(doc["threshold"])
        config = TrainingConfig.from_dict(doc["training_config"])
    except (KeyError, TypeError, ValueError, IndexError, SstsError) as exc:
        raise CheckpointError(f"the checkpoint's metadata is incomplete or invalid ({exc!r})") from exc
    try:
        model.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"the checkpoint's weights do not fit the network: {exc}") from exc
    model.eval()
    return Checkpoint(
        model=model,
        input_size=input_size,
        threshold=threshold,
        training_config=config,
        calibration=dict(doc.get("calibration") or {}),
        versions={str(k): str(v) for k, v in (doc.get("versions") or {}).items()},
        metadata=doc,
    )


def _metadata(data: bytes) -> dict[str, Any]:
    """The JSON document in the safetensors header (8-byte little-endian length, then JSON)."""
    what = "not an SSTS segmentation checkpoint (expected a safetensors file written by ssts)"
    if len(data) < 8:
        raise CheckpointError(f"{what}: only {len(data)} bytes")
    (length,) = struct.unpack("<Q", data[:8])
    if length > len(data) - 8:
        raise CheckpointError(f"{what}: the header claims {length} bytes but {len(data) - 8} follow (truncated?)")
    try:
        header = json.loads(bytes(data[8 : 8 + length]).decode("utf-8"))
        text = header["__metadata__"][METADATA_KEY]
        doc = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise CheckpointError(f"{what}: no readable '{METADATA_KEY}' metadata ({exc!r})") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        named = doc.get("format") if isinstance(doc, dict) else None
        raise CheckpointError(f"{what}: its metadata names format {named!r}, expected {FORMAT!r}")
    version = doc.get("format_version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise CheckpointError(
            f"checkpoint format version {version!r} is newer than this ssts reads ({FORMAT_VERSION}); upgrade ssts"
        )
    return doc


def _version(package: str) -> str:
    try:
        return importlib_metadata.version(package)
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, torch.Tensor):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")

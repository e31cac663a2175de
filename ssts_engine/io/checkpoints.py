"""Checkpoint files: the segmentation network's (`checkpoint_to_bytes`) and torchvision-format
pretrained weights."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import CheckpointError, PretrainedWeightsError
from ._files import PathLike, _read_bytes, _write_atomic

if TYPE_CHECKING:
    from ..segmentation.checkpoint import Checkpoint

def read_state_dict(path: PathLike) -> dict[str, Any]:
    """A torch state dict file (e.g. torchvision's resnet18 .pth) as {key: tensor} on the CPU.

    Loaded with `weights_only=True`: tensors and plain containers only, no pickled code.

    Raises:
        PretrainedWeightsError: the file is missing, not a torch file, or not a dict of tensors.
    """
    import torch  # here, not at the top: the rest of io does not need torch's import time

    if not Path(path).is_file():
        raise PretrainedWeightsError(f"{path}: no such file")
    try:
        state = torch.load(str(path), weights_only=True, map_location="cpu")
    except Exception as exc:  # torch raises pickle, zip, EOF and runtime errors alike
        raise PretrainedWeightsError(
            f"{path}: not a readable torch state dict ({type(exc).__name__}: {exc}); expected a file saved "
            "with torch.save(model.state_dict(), path), such as torchvision's resnet18 weights"
        ) from exc
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise PretrainedWeightsError(
            f"{path}: holds a {type(state).__name__}, not a state dict of tensors; save model.state_dict()"
        )
    return {str(k): v for k, v in state.items()}


def write_checkpoint(path: PathLike, data: bytes) -> None:
    """Write segmentation checkpoint bytes (`checkpoint_to_bytes`) atomically."""
    _write_atomic(path, data)


def read_checkpoint(path: PathLike) -> Checkpoint:
    """Read a segmentation checkpoint; errors name the file.

    Raises:
        CheckpointError: the file is missing, unreadable or not an SSTS checkpoint.
    """
    from ..segmentation.checkpoint import checkpoint_from_bytes

    data = _read_bytes(path, CheckpointError)
    try:
        return checkpoint_from_bytes(data)
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: {exc}") from exc

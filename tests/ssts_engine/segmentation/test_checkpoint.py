"""Checkpoints: safetensors bytes that give the same network back, and clear errors on anything else."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest
import safetensors.torch
import torch

from ssts_engine import io
from ssts_engine.errors import CheckpointError
from ssts_engine.segmentation import TrainedModel, TrainingConfig, checkpoint_from_bytes, checkpoint_to_bytes, train

T_CAM_ROBOT = np.array([[1, 0, 0, 5.0], [0, 1, 0, -2.5], [0, 0, 1, 140.0], [0, 0, 0, 1]])


@pytest.fixture(scope="module")
def trained() -> TrainedModel:
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 255, (30, 44, 3), dtype=np.uint8) for _ in range(3)]
    masks = [(rng.random((30, 44)) < 0.2).astype(np.uint8) for _ in range(3)]
    return train(images, masks, TrainingConfig(input_size=32, epochs=1, batch_size=2, device="cpu"))


def test_round_trip_gives_identical_outputs_and_the_metadata(trained: TrainedModel) -> None:
    data = checkpoint_to_bytes(trained, calibration={"T_cam_robot": T_CAM_ROBOT, "score": np.float64(0.83)})
    assert isinstance(data, bytes)
    ckpt = checkpoint_from_bytes(data)
    x = torch.rand(2, 3, 32, 32)
    with torch.inference_mode():
        torch.testing.assert_close(ckpt.model(x), trained.model(x), rtol=0, atol=0)
    assert not ckpt.model.training
    assert ckpt.input_size == 32 and ckpt.threshold == 0.5
    assert ckpt.training_config == trained.config
    np.testing.assert_array_equal(np.array(ckpt.calibration["T_cam_robot"]), T_CAM_ROBOT)
    assert ckpt.calibration["score"] == 0.83
    assert ckpt.versions["torch"] == torch.__version__ and "ssts" in ckpt.versions
    assert ckpt.metadata["history"]["best_epoch"] == trained.history.best_epoch
    assert checkpoint_from_bytes(checkpoint_to_bytes(trained, threshold=0.3)).threshold == 0.3


def test_the_file_is_plain_safetensors(trained: TrainedModel) -> None:
    tensors = safetensors.torch.load(checkpoint_to_bytes(trained))
    torch.testing.assert_close(tensors["conv1.weight"], trained.model.conv1.weight.detach())
    assert len(tensors) == len(trained.model.state_dict())


def _with_metadata(trained: TrainedModel, change: dict[str, object]) -> bytes:
    """A checkpoint whose metadata document is altered, the tensors kept."""
    data = checkpoint_to_bytes(trained)
    (n,) = struct.unpack("<Q", data[:8])
    doc = json.loads(json.loads(data[8 : 8 + n])["__metadata__"]["ssts"])
    doc.update(change)
    tensors = safetensors.torch.load(data)
    return safetensors.torch.save(tensors, metadata={"ssts": json.dumps(doc)})


def test_corrupt_or_foreign_bytes_are_refused(trained: TrainedModel) -> None:
    data = checkpoint_to_bytes(trained)
    with pytest.raises(CheckpointError, match="not an SSTS segmentation checkpoint"):
        checkpoint_from_bytes(b"")
    with pytest.raises(CheckpointError, match="not an SSTS segmentation checkpoint"):
        checkpoint_from_bytes(b"\x89PNG\r\n\x1a\n" + bytes(100))
    with pytest.raises(CheckpointError, match="truncated"):
        checkpoint_from_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="not an SSTS segmentation checkpoint"):
        checkpoint_from_bytes(data[:8] + b"#" + data[9:])
    with pytest.raises(CheckpointError, match="no readable 'ssts' metadata"):
        checkpoint_from_bytes(safetensors.torch.save({"w": torch.zeros(3)}))
    with pytest.raises(CheckpointError, match="format"):
        checkpoint_from_bytes(_with_metadata(trained, {"format": "something-else"}))
    with pytest.raises(CheckpointError, match="newer than this ssts reads"):
        checkpoint_from_bytes(_with_metadata(trained, {"format_version": 99}))
    with pytest.raises(CheckpointError, match="do not fit the network"):
        checkpoint_from_bytes(_with_metadata(trained, {"network": {"up_channels": [32, 32]}}))
    with pytest.raises(CheckpointError, match="metadata is incomplete"):
        checkpoint_from_bytes(_with_metadata(trained, {"input_size": None}))


def test_calibration_that_json_cannot_hold_is_refused(trained: TrainedModel) -> None:
    with pytest.raises(CheckpointError, match="JSON"):
        checkpoint_to_bytes(trained, calibration={"score": float("nan")})
    with pytest.raises(CheckpointError, match="JSON"):
        checkpoint_to_bytes(trained, calibration={"what": object()})
    with pytest.raises(CheckpointError, match="threshold"):
        checkpoint_to_bytes(trained, threshold=1.0)


def test_io_writes_and_reads_checkpoint_files(trained: TrainedModel, tmp_path: Path) -> None:
    path = tmp_path / "models" / "tool.safetensors"
    io.write_checkpoint(path, checkpoint_to_bytes(trained, calibration={"score": 0.5}))
    assert io.read_checkpoint(path).calibration == {"score": 0.5}
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"12345678 garbage")
    with pytest.raises(CheckpointError, match=r"bad\.safetensors: not an SSTS"):
        io.read_checkpoint(bad)
    with pytest.raises(CheckpointError, match="cannot read"):
        io.read_checkpoint(tmp_path / "absent.safetensors")

"""`client.calibrations`, `client.models`, `client.segmentations`: what the jobs produced."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from ._http import Transport
from .errors import ClientError
from .models import Calibration, Segmentation, TrainedModel


class Calibrations:
    def __init__(self, transport: Transport) -> None:
        self._t = transport

    def list(self, surgery_id: str) -> list[Calibration]:
        """Every calibration of the surgery, newest first."""
        doc = self._t.json("GET", f"/v1/surgeries/{surgery_id}/calibration")
        return [Calibration.from_json(item) for item in doc["items"]]

    def latest(self, surgery_id: str) -> Calibration | None:
        """The newest calibration, or None before any."""
        doc = self._t.json("GET", f"/v1/surgeries/{surgery_id}/calibration")
        return Calibration.from_json(doc["latest"]) if doc.get("latest") else None

    def trace(self, surgery_id: str, calibration_id: str) -> dict[str, Any]:
        """The search trace, as the CLI's calibration.json."""
        doc: dict[str, Any] = self._t.json("GET", f"/v1/surgeries/{surgery_id}/calibrations/{calibration_id}/trace")
        return doc


class Models:
    def __init__(self, transport: Transport) -> None:
        self._t = transport

    def list(self, surgery_id: str) -> list[TrainedModel]:
        """Every trained model of the surgery, newest first."""
        doc = self._t.json("GET", f"/v1/surgeries/{surgery_id}/models")
        return [TrainedModel.from_json(item) for item in doc["items"]]

    def get(self, surgery_id: str, model_id: str) -> TrainedModel:
        return TrainedModel.from_json(self._t.json("GET", f"/v1/surgeries/{surgery_id}/models/{model_id}"))

    def download_checkpoint(
        self, surgery_id: str, path: str | os.PathLike[str], *, model_id: str | None = None
    ) -> Path:
        """Write the model's safetensors checkpoint (the newest model's when `model_id` is None)
        to `path`, atomically; `ssts segment --model FILE` reads it."""
        if model_id is None:
            models = self.list(surgery_id)
            if not models:
                raise ClientError(f"surgery {surgery_id} has no trained model yet: run a train or pipeline job")
            model_id = models[0].id
        return self._t.download(f"/v1/surgeries/{surgery_id}/models/{model_id}/checkpoint", path)


class Segmentations:
    def __init__(self, transport: Transport) -> None:
        self._t = transport

    def list(self, surgery_id: str) -> list[Segmentation]:
        """Every segmentation of the surgery, newest first."""
        doc = self._t.json("GET", f"/v1/surgeries/{surgery_id}/segmentations")
        return [Segmentation.from_json(item) for item in doc["items"]]

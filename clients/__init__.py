"""Python client and CLI (`ssts-client`) of the SSTS service. Needs httpx, rich and typer only:
no torch, numpy, server or engine, so it installs on labelling machines (docs/client.md)."""

from .client import DEFAULT_URL, Client
from .errors import ApiError, ClientError, ConnectionFailed, JobFailed, JobTimeout
from .models import (
    Calibration,
    Correction,
    CorrectionArm,
    CorrectionsStored,
    Job,
    JobError,
    Segmentation,
    SuggestedFrame,
    Surgery,
    TrainedModel,
    Upload,
)

__all__ = [
    "DEFAULT_URL",
    "ApiError",
    "Calibration",
    "Client",
    "ClientError",
    "ConnectionFailed",
    "Correction",
    "CorrectionArm",
    "CorrectionsStored",
    "Job",
    "JobError",
    "JobFailed",
    "JobTimeout",
    "Segmentation",
    "SuggestedFrame",
    "Surgery",
    "TrainedModel",
    "Upload",
]

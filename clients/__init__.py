"""Python client and CLI (`ssts-client`) of the SSTS service. Needs httpx, rich and typer only:
no torch, numpy, server or engine, so it installs on labelling machines (docs/client.md)."""

from .client import DEFAULT_URL, Client
from .errors import ApiError, ClientError, ConnectionFailed, JobFailed, JobTimeout
from .models import Calibration, Job, JobError, Segmentation, Surgery, TrainedModel, Upload

__all__ = [
    "DEFAULT_URL",
    "ApiError",
    "Calibration",
    "Client",
    "ClientError",
    "ConnectionFailed",
    "Job",
    "JobError",
    "JobFailed",
    "JobTimeout",
    "Segmentation",
    "Surgery",
    "TrainedModel",
    "Upload",
]

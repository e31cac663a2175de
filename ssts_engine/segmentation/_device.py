"""Where the network runs: "auto" takes CUDA, then Apple's MPS, then the CPU."""

from __future__ import annotations

import torch

from ..errors import SstsError

DEVICES = ("auto", "cpu", "cuda", "mps")


def resolve_device(name: str) -> torch.device:
    """The torch device for `name` ("auto", "cpu", "cuda", "cuda:1", "mps").

    Raises:
        SstsError: an unknown name, or a device this machine does not have.
    """
    kind = name.split(":", 1)[0]
    if kind not in DEVICES:
        raise SstsError(f"unknown device {name!r}; expected one of {list(DEVICES)} (or 'cuda:N')")
    if kind == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        if torch.backends.mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    if kind == "cuda" and not torch.cuda.is_available():
        raise SstsError(f"device {name!r} requested but CUDA is not available here; use 'auto' or 'cpu'")
    if kind == "mps" and not torch.backends.mps.is_available():
        raise SstsError(f"device {name!r} requested but MPS is not available here; use 'auto' or 'cpu'")
    return torch.device(name)

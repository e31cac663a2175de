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


def inference_precision(device: torch.device, mixed_precision: bool | None = None) -> torch.dtype | None:
    """The autocast type inference runs in on `device`, None for float32.

    mixed_precision None (the default): float16 on CUDA, float32 elsewhere. True: also bfloat16
    on a CPU with AMX tiles, where the network runs about twice as fast as in float32 and its
    masks move by a few pixels in ten thousand (docs/benchmarks.md, `bench/precision.py`); a
    CPU without AMX stays in float32, where bfloat16 would be slower. False: float32 everywhere.
    """
    if mixed_precision is False:
        return None
    if device.type == "cuda":
        return torch.float16
    if device.type == "cpu" and mixed_precision and _cpu_has_amx():
        return torch.bfloat16
    return None


def _cpu_has_amx() -> bool:
    probe = getattr(torch.cpu, "_is_amx_tile_supported", None)  # private; where it is gone, no AMX is assumed
    return bool(probe is not None and probe() and torch.backends.mkldnn.is_available())  # type: ignore[no-untyped-call]

"""The torch device a model runs on, from a config's ``device`` string."""

from __future__ import annotations

import torch


def resolve_device(device: str) -> torch.device:
    """``"cpu"``, ``"cuda"`` (error if there is none) or ``"auto"``."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise ValueError(f"unknown device {device!r}; valid: cpu, cuda, cuda:N, auto") from e
    # other torch device types (mps, meta, xpu, ...) are not supported; the cpu is cpu or cpu:0
    if dev.type not in ("cpu", "cuda") or (dev.type == "cpu" and dev.index not in (None, 0)):
        raise ValueError(f"unsupported device {device!r}; valid: cpu, cuda, cuda:N, auto")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for but torch sees no CUDA device")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(f"device {device!r} was asked for but torch sees "
                         f"{torch.cuda.device_count()} CUDA device(s)")  # fmt: skip
    return dev

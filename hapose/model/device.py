"""Which torch device a run uses."""

from __future__ import annotations

from hapose.errors import ConfigError


def resolve_device(name: str) -> str:
    """``auto`` -> ``cuda`` when torch sees a CUDA device, else ``cpu``; ``cpu`` and ``cuda`` as
    asked.

    Raises:
        ConfigError: an unknown name, or ``cuda`` without a CUDA device.
    """
    import torch

    if name not in ("auto", "cpu", "cuda"):
        raise ConfigError(f"--device {name!r}: expected cpu, cuda or auto")
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ConfigError("--device cuda asked but torch sees no CUDA device; use --device cpu")
    return name

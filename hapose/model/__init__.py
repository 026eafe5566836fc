"""The hierarchical-attention pose network (DGCNN encoder, two attention stages, pose decoder),
its input sampling, its loss and its checkpoint files.

Names are imported on first use, so that the config and the sampling (pure pydantic and numpy)
do not load torch.
"""

from __future__ import annotations

import importlib

_WHERE = {
    "AttentionConfig": "config",
    "CrossScanConfig": "config",
    "DecoderConfig": "config",
    "DifferenceConfig": "config",
    "EncoderConfig": "config",
    "ExtensionsConfig": "config",
    "ModelConfig": "config",
    "SamplingConfig": "config",
    "SampledScans": "sampling",
    "ScanSampler": "sampling",
    "LossConfig": "loss",
    "pose_loss": "loss",
    "HAPoseNet": "network",
    "Checkpoint": "checkpoint",
    "load_checkpoint": "checkpoint",
    "read_checkpoint": "checkpoint",
    "write_checkpoint": "checkpoint",
    "resolve_device": "device",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)


def __dir__() -> list[str]:
    return __all__

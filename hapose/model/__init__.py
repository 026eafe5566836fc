"""The hierarchical-attention pose network (DGCNN encoder, two attention stages, pose decoder),
its input sampling, its loss and its checkpoint files."""

from hapose.model.checkpoint import load_model, read_checkpoint, write_checkpoint
from hapose.model.config import (
    AttentionConfig,
    CrossScanConfig,
    DecoderConfig,
    DifferenceConfig,
    EncoderConfig,
    ExtensionsConfig,
    ModelConfig,
    SamplingConfig,
)
from hapose.model.device import resolve_device
from hapose.model.loss import LossConfig, pose_loss
from hapose.model.network import HAPoseNet
from hapose.model.sampling import SampledScans, ScanSampler

__all__ = [
    "AttentionConfig",
    "CrossScanConfig",
    "DecoderConfig",
    "DifferenceConfig",
    "EncoderConfig",
    "ExtensionsConfig",
    "HAPoseNet",
    "LossConfig",
    "ModelConfig",
    "SampledScans",
    "SamplingConfig",
    "ScanSampler",
    "load_model",
    "pose_loss",
    "read_checkpoint",
    "resolve_device",
    "write_checkpoint",
]

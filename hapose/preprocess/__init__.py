"""Per-scan preprocessing: crop, KITTI correction, voxel, ground removal, normals, padding."""

from hapose.preprocess.config import PreprocessConfig, load_preprocess_config
from hapose.preprocess.scan import STEPS, ScanResult, preprocess_scan, too_few_points
from hapose.preprocess.steps import CHANNELS

__all__ = [
    "CHANNELS",
    "PreprocessConfig",
    "STEPS",
    "ScanResult",
    "load_preprocess_config",
    "preprocess_scan",
    "too_few_points",
]
